"""Model pieces, losses and metrics, training, DDP, checkpoints, Predictor."""

import itertools
import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from partmotion_core import Predictor
from partmotion_core.apps.train import (
    TrainConfig,
    parse_category_weights,
    sample_weights,
    spread,
    train,
    training_loss,
)
from partmotion_core.checkpoint import load_checkpoint, save_checkpoint
from partmotion_core.data.articulated import rotation_about
from partmotion_core.data.dataset import DatasetSpec, generate
from partmotion_core.data.observe import ObservationConfig
from partmotion_core.data.samples import SampleConfig
from partmotion_core.metrics import chamfer, emd, emd_loss, huber, part_pose_error
from partmotion_core.model import (
    ModelConfig,
    PartMotionModel,
    ball_query,
    cross_attention,
    farthest_point_sample,
    local_rotation,
    nearest_displacements,
    query_grid,
    scatter_to_grid,
    screw_scale,
)
from partmotion_core.predictor import check_reach

TINY = ModelConfig(
    points=128,
    sa1_points=32,
    sa1_k=8,
    sa1_mlp=(8, 16),
    sa2_points=16,
    sa2_k=8,
    sa2_mlp=(16, 32),
    point_dim=16,
    pose_dim=8,
    art_channels=8,
    grid=8,
    unet_channels=(8, 16),
    decoder_hidden=(32,),
)


def batch(b=2, n=128, j=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    p1 = torch.rand(b, n, 3, generator=g) - 0.5
    p2 = torch.rand(b, n, 3, generator=g) - 0.5
    poses = [torch.rand(b, j, generator=g) for _ in range(3)]
    mask = torch.tensor([[True] + [False] * (j - 1)] * b)
    return p1, poses[0], p2, poses[1], poses[2], mask


@pytest.mark.parametrize("use_grid", [True, False])
def test_shapes_and_rigidity(use_grid):
    torch.manual_seed(0)
    model = PartMotionModel(replace(TINY, use_grid=use_grid))
    for p in model.decoder.net[-1].parameters():  # leave the identity start to see real transforms
        torch.nn.init.normal_(p, std=0.5)
    p1, ph1, p2, ph2, ph3, mask = batch()
    out = model(p1, ph1, p2, ph2, ph3, mask)
    assert out.shape == p1.shape
    enc = model.encode(p1, ph1, p2, ph2, mask)
    rot, t = model.transforms(enc, p1, ph3)
    assert rot.shape == (2, 128, 3, 3) and t.shape == (2, 128, 3)
    assert not torch.allclose(t, torch.zeros_like(t), atol=1e-3)  # a real motion, not the identity
    eye = torch.eye(3).expand_as(rot)
    assert torch.allclose(rot @ rot.transpose(-1, -2), eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(rot), torch.ones(2, 128), atol=1e-5)


def test_untrained_decoder_starts_at_identity():
    model = PartMotionModel(TINY)
    p1, ph1, p2, ph2, ph3, mask = batch()
    assert torch.allclose(model(p1, ph1, p2, ph2, ph3, mask), p1, atol=1e-6)


def screw_decoder(w, c, v, feat_dim=4):
    """A 1-joint screw decoder whose output is the constant (w, c, v) for every point."""
    from partmotion_core.model import MotionDecoder

    dec = MotionDecoder(replace(TINY, n_joints=1), feat_dim=feat_dim)
    with torch.no_grad():
        dec.net[-1].bias.copy_(torch.tensor([*w, *c, *v], dtype=torch.float32))
    return dec


def test_screw_decoder_is_the_closed_form_joint_motion():
    w, c, v = (0.0, 0.0, 1.0), (0.3, -0.2, 0.0), (0.0, 0.0, 0.0)
    dec = screw_decoder(w, c, v)
    feat = torch.randn(1, 10, 4)
    rot, t = dec(feat, torch.tensor([[0.7]]))
    expect = torch.tensor(rotation_about(np.array(w), 0.7), dtype=torch.float32)
    assert torch.allclose(rot[0, 0], expect, atol=1e-6)
    c_t = torch.tensor(c)
    assert torch.allclose(rot[0, 0] @ c_t + t[0, 0], c_t, atol=1e-6)  # the pivot stays put
    rot, t = screw_decoder((0, 0, 0), (0, 0, 0), (1.0, 2.0, 0))(feat, torch.tensor([[0.1]]))
    assert torch.allclose(rot, torch.eye(3).expand_as(rot)) and torch.allclose(
        t[0, 0], torch.tensor([0.1, 0.2, 0.0])
    )


def test_local_rotation_recovers_the_rotation_and_its_pivot():
    """A small rigid rotation of a solid cloud: ω comes back (shrunk a little by the smoothing and
    the ridge), and the pivot cue points at the hinge line; on a flat leaf (only in-plane
    derivatives) the axis and its sign still come back."""
    g = torch.Generator().manual_seed(0)
    w = torch.tensor([0.0, 0.0, 0.02])
    hinge = torch.tensor([-0.3, 0.1, 0.0])
    solid = torch.rand(1, 2000, 3, generator=g)
    d = torch.cross(w.expand_as(solid), solid - hinge, dim=-1)  # the velocity field of the rotation
    omega, pivot = local_rotation(solid, d).split(3, dim=-1)
    cos = torch.nn.functional.cosine_similarity(omega, w.expand_as(omega), dim=-1)
    assert (
        cos.min() > 0.98
        and 0.5 * w.norm() < omega.norm(dim=-1).min()
        and omega.norm(dim=-1).max() < 1.1 * w.norm()
    )
    to_hinge = hinge - solid
    to_hinge[..., 2] = 0
    assert torch.nn.functional.cosine_similarity(pivot, to_hinge, dim=-1).mean() > 0.95
    for sign in (1.0, -1.0):
        leaf = torch.rand(1, 400, 3, generator=g) * torch.tensor([0.5, 0.0, 1.0])
        moved = leaf @ torch.tensor(rotation_about(np.array([0.0, 0.0, sign]), 0.3), dtype=torch.float32).T
        omega = local_rotation(leaf, moved - leaf)[0, :, :3].mean(0)
        assert omega[2] * sign > 0.05 and omega[:2].abs().max() < 0.05 * omega[2].abs()


def test_moving_cues_match_a_closed_leaf_to_the_open_leaf():
    """A leaf closed against a cabinet's shelves (frame 1) and opened 40° about its hinge (frame 2).
    The closed leaf's nearest points in frame 2 are the shelf edges just behind it; its nearest
    moved points are the open leaf, which is where it went. Static points keep their nearest match."""
    g = torch.Generator().manual_seed(0)
    u = torch.rand(600, 2, generator=g)
    # x along the leaf, hinge at x = 0
    leaf = torch.stack([u[:, 0] * 0.5, torch.zeros(600), u[:, 1] * 0.5], -1)
    shelves = torch.stack(
        [
            torch.rand(600, generator=g) * 0.5,
            0.03 + 0.3 * torch.rand(600, generator=g),
            torch.randint(0, 5, (600,), generator=g) * 0.125,
        ],
        -1,
    )
    open_leaf = leaf @ torch.tensor(rotation_about(np.array([0.0, 0.0, -1.0]), 0.7), dtype=torch.float32).T
    closed = torch.cat([leaf, shelves])[None]
    opened = torch.cat(
        [open_leaf[torch.randperm(600, generator=g)], shelves[torch.randperm(600, generator=g)]]
    )[None]
    truth = open_leaf - leaf  # where each leaf point went
    far = leaf[:, 0] > 0.2  # leaf points that moved well beyond the shelves' spacing

    def nearest_displacement(a, b, moving=False):  # frame a's side of the pair
        if not moving:  # the plain nearest point, for comparison
            return b[:, torch.cdist(a, b).argmin(dim=-1)[0]] - a
        return nearest_displacements(a, b)[0]

    near = nearest_displacement(closed, opened)[0, :600]
    moving = nearest_displacement(closed, opened, moving=True)[0, :600]
    err = lambda d: (d - truth)[far].norm(dim=-1).mean()
    assert err(moving) < 0.5 * err(near)
    # the open leaf's nearest point, not its own
    assert torch.nn.functional.cosine_similarity(moving[far], truth[far], dim=-1).mean() > 0.85
    assert torch.equal(
        nearest_displacement(closed, opened, moving=True)[0, 600:],
        nearest_displacement(closed, opened)[0, 600:],
    )
    # a small cloud resampled with repeats (as the Predictor does): the duplicates do not shrink the spacing
    twice = torch.cat([closed, closed], dim=1)
    assert torch.equal(
        nearest_displacement(twice, opened, moving=True)[0, :1200],
        nearest_displacement(closed, opened, moving=True)[0],
    )
    # two frames that did not move: every match is the nearest point
    assert torch.equal(
        nearest_displacement(closed, closed.flip(1), moving=True),
        nearest_displacement(closed, closed.flip(1)),
    )


def test_screw_scale_is_the_masked_pose_change():
    p1, p3 = torch.tensor([[0.2, 1.0, 0.0]]), torch.tensor([[1.0, 3.0, 9.0]])
    mask = torch.tensor([[True, True, False]])
    assert torch.allclose(screw_scale(p1, p3, mask), torch.tensor([[0.8, 2.0, 0.0]]))


def test_predictor_scales_prismatic_joints_like_the_points(tmp_path):
    model = PartMotionModel(replace(TINY, n_joints=1, use_grid=False))
    # slide along x, 1 canonical unit per unit
    model.decoder = screw_decoder(
        (0, 0, 0), (0, 0, 0), (1.0, 0, 0), feat_dim=model.decoder.net[0].in_features
    )
    save_checkpoint(
        tmp_path / "s.pt",
        model,
        TrainConfig(),
        {"spec": {}, "categories": [], "n_joints": 1},
        1,
        None,
        {},
        0.0,
    )
    p = Predictor.load(tmp_path / "s.pt")
    cloud = np.random.default_rng(0).random((500, 3)) * 3.0  # metres; canonical scale is about 3
    state = p.encode(cloud, 0.0, cloud + [0.05, 0, 0], 0.05, prismatic=[True])
    moved = p.predict(state, 0.2)[0]
    # 0.2 m, whatever the scale
    np.testing.assert_allclose(moved - cloud, np.tile([0.2, 0, 0], (500, 1)), atol=1e-5)


def test_grid_query_is_exact_on_linear_fields():
    k, e = 9, 0.6
    coords = torch.linspace(-e, e, k, dtype=torch.float64)
    z, y, x = torch.meshgrid(coords, coords, coords, indexing="ij")  # (D, H, W) = (z, y, x)
    a = torch.tensor([[1.5, -2.0, 0.7], [0.2, 0.4, -3.0]], dtype=torch.float64)
    b = torch.tensor([0.3, -1.0], dtype=torch.float64)
    nodes = torch.stack([x, y, z], -1)
    grid = (nodes @ a.T + b).permute(3, 0, 1, 2).unsqueeze(0)  # (1, 2, K, K, K)
    pts = (torch.rand(1, 5000, 3, dtype=torch.float64) * 2 - 1) * e
    got = query_grid(grid, pts, e)[0]
    assert torch.allclose(got, pts[0] @ a.T + b, atol=1e-9)


def test_scatter_mean_bins_points_to_their_nearest_node():
    k, e = 5, 0.6
    pts = torch.tensor([[[-0.6, -0.6, -0.6], [-0.55, -0.6, -0.62], [0.6, 0.6, 0.6], [0.0, 0.0, 0.0]]])
    feats = torch.tensor([[[1.0], [3.0], [5.0], [7.0]]])
    grid = scatter_to_grid(pts, feats, k, e)
    assert grid.shape == (1, 2, k, k, k)
    assert grid[0, 0, 0, 0, 0] == 2.0 and grid[0, 1, 0, 0, 0] == 1.0  # mean of 1 and 3, occupied
    assert grid[0, 0, 4, 4, 4] == 5.0 and grid[0, 0, 2, 2, 2] == 7.0
    assert grid[0, 1].sum() == 3  # three occupied nodes


def test_pointnet_sampling_and_grouping():
    xyz = torch.rand(2, 300, 3)
    idx = farthest_point_sample(xyz, 40)
    assert idx.shape == (2, 40) and all(len(set(i.tolist())) == 40 for i in idx)
    centres = torch.gather(xyz, 1, idx.unsqueeze(-1).expand(-1, -1, 3))
    group = ball_query(xyz, centres, 0.2, 16)
    members = torch.gather(xyz, 1, group.reshape(2, -1, 1).expand(-1, -1, 3)).reshape(2, 40, 16, 3)
    assert ((members - centres.unsqueeze(2)).norm(dim=-1) <= 0.2 + 1e-6).all()


def test_cross_attention_formula():
    h1, h2 = torch.randn(1, 5, 4), torch.randn(1, 7, 4)
    h = cross_attention(h1, h2)
    attn = torch.softmax(h1[0] @ h2[0].T / 2.0, dim=-1)
    assert torch.allclose(h[0], torch.cat([h1[0], attn @ h2[0]], -1), atol=1e-6)


def test_decoder_moves_50k_points():
    model = PartMotionModel(TINY).eval()
    p1, ph1, p2, ph2, ph3, mask = batch(b=1)
    with torch.no_grad():
        enc = model.encode(p1, ph1, p2, ph2, mask)
        dense = torch.rand(1, 50_000, 3) - 0.5
        out = model.decode(enc, dense, ph3)
    assert out.shape == (1, 50_000, 3) and torch.isfinite(out).all()


def brute_emd(a, b):
    return min(np.linalg.norm(a - b[list(p)], axis=1).mean() for p in itertools.permutations(range(len(b))))


def test_metrics_against_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b = rng.random((6, 3)), rng.random((6, 3))
        assert emd(a, b) == pytest.approx(brute_emd(a, b))
        d = np.linalg.norm(a[:, None] - b[None], axis=-1)
        assert chamfer(a, b) == pytest.approx((d.min(1).mean() + d.min(0).mean()) / 2)
    pts = rng.random((50, 3))
    axis = np.array([0.0, 0.6, 0.8])
    moved = pts @ rotation_about(axis, 0.5).T + [0.1, 0, 0]
    assert part_pose_error(pts, moved, False, axis, 0.5) == pytest.approx(0, abs=1e-5)
    assert part_pose_error(pts, moved, False, axis, 0.4) == pytest.approx(np.degrees(0.1), abs=1e-4)
    assert part_pose_error(pts, pts + axis * 0.2, True, axis, 0.25) == pytest.approx(0.05)


def test_emd_loss_uses_the_exact_matching():
    rng = np.random.default_rng(1)
    a, b = rng.random((1, 6, 3)), rng.random((1, 6, 3))
    w = torch.ones(1, 6)
    got = emd_loss(torch.tensor(a), torch.tensor(b), w, w)
    best = min(
        itertools.permutations(range(6)), key=lambda p: np.linalg.norm(a[0] - b[0][list(p)], axis=1).mean()
    )
    d = torch.tensor(np.linalg.norm(a[0] - b[0][list(best)], axis=1))
    assert float(got) == pytest.approx(float(huber(d).mean()))  # Huber of the exact EMD matching
    # the moving-part weight shifts the loss towards the weighted points' matched distances
    heavy = torch.tensor([[10.0, 1, 1, 1, 1, 1]])
    assert float(emd_loss(torch.tensor(a), torch.tensor(b), heavy, w)) != pytest.approx(float(got))


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    spec = DatasetSpec(
        categories=["laptop", "door"],
        objects_per_category=4,
        samples_per_object=4,
        seed=3,
        sample=SampleConfig(ObservationConfig(points=192)),
    )
    generate(out, spec, workers=1, progress=False)
    return out


def test_training_lowers_the_loss_on_a_fixed_batch(tiny_data):
    from partmotion_core.apps.train import Batches
    from partmotion_core.data.dataset import load_split

    torch.manual_seed(0)
    model = PartMotionModel(TINY)
    b = Batches(load_split(tiny_data, "train"), TINY.n_joints)
    gen = torch.Generator().manual_seed(0)
    fixed = b.get(torch.arange(4), TINY.points, gen)
    tcfg = TrainConfig()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        pred = model(
            fixed["points1"],
            fixed["pose1"],
            fixed["points2"],
            fixed["pose2"],
            fixed["pose3"],
            fixed["mask"],
            return_screw=True,
        )
        loss = training_loss(*pred, fixed, tcfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:3])


@pytest.mark.parametrize(
    "categories,units",
    [(["laptop", "door"], "joint"), (["table", "refrigerator"], "joint"), (["table", "oven"], "fraction")],
)
def test_screw_targets_reproduce_the_true_motion(tmp_path, categories, units):
    """The generator's screw for every point, applied by the decoder's own formula and scale, moves
    I1 onto the true positions at φ3: data, targets and decoder agree."""
    from partmotion_core.apps.train import Batches, screw_targets
    from partmotion_core.data.dataset import load_split
    from partmotion_core.model import MotionDecoder, screw_scale

    spec = DatasetSpec(
        categories=categories,
        objects_per_category=3,
        samples_per_object=3,
        seed=9,
        sample=SampleConfig(ObservationConfig(points=256), pose_units=units),
    )
    generate(tmp_path / "d", spec, workers=1, progress=False)
    data = load_split(tmp_path / "d", "train")
    if units == "fraction":
        assert (
            data["pose1"].min() >= 0
            and data["pose1"].max() <= 1
            and (data["joint_rate"][data["joint_mask"]] != 1).all()
        )
    b = Batches(data, 3)
    x = b.get(torch.arange(b.size), 256, torch.Generator().manual_seed(0))
    target, _ = screw_targets(x)
    rot, t = MotionDecoder.apply_screw(target, screw_scale(x["pose1"], x["pose3"], x["mask"]))
    moved = torch.einsum("bmij,bmj->bmi", rot, x["points1"]) + t
    assert torch.allclose(moved, x["target1"], atol=2e-5)


def test_train_on_two_datasets_together(tiny_data, tmp_path):
    spec = DatasetSpec(
        categories=["cabinet"],
        objects_per_category=3,
        samples_per_object=4,
        seed=3,
        sample=SampleConfig(ObservationConfig(points=192), move="one"),
    )
    generate(tmp_path / "cab", spec, workers=1, progress=False)
    # only the second dataset's samples are drawn: they must be there, their one joint padded
    tcfg = TrainConfig(steps=2, batch_size=2, eval_samples=4, category_weights="door=0,laptop=0")
    best = train([tiny_data, tmp_path / "cab"], tmp_path / "run", TINY, tcfg, progress=False)
    _, ckpt = load_checkpoint(best)
    assert ckpt["data"]["categories"] == ["cabinet", "door", "laptop"] and len(ckpt["data"]["specs"]) == 2
    assert ckpt["data"]["specs"][1]["sample"]["move"] == "one"


def test_train_writes_logs_and_checkpoints_and_resumes(tiny_data, tmp_path):
    tcfg = TrainConfig(steps=4, batch_size=2, eval_every=2, eval_samples=4)
    best = train(tiny_data, tmp_path / "run", TINY, tcfg, progress=False)
    assert best.is_file()
    for name in ("last.pt", "log.csv", "log.json", "curves.png"):
        assert (tmp_path / "run" / name).is_file()
    rows = json.loads((tmp_path / "run" / "log.json").read_text())
    assert [r["step"] for r in rows] == [1, 2, 3, 4] and "val_epe_moving" in rows[1]
    train(tiny_data, tmp_path / "run", TINY, replace(tcfg, steps=6), resume=True, progress=False)
    assert [r["step"] for r in json.loads((tmp_path / "run" / "log.json").read_text())] == [1, 2, 3, 4, 5, 6]


def test_category_weights_parse_and_weigh_the_draws(tiny_data, tmp_path):
    assert parse_category_weights(" door=3, table=0.5 ") == {"door": 3.0, "table": 0.5}
    assert parse_category_weights("") == {}
    for bad in ("door", "door=x", "door=-1", "=2", "door=nan"):
        with pytest.raises(ValueError, match="category_weights"):
            parse_category_weights(bad)
    cats = np.array(["laptop", "door", "door", "oven"])
    assert sample_weights(cats, "") is None
    assert sample_weights(cats, "door=0,oven=2").tolist() == [1.0, 0.0, 0.0, 2.0]
    with pytest.raises(ValueError, match="lacks: table"):
        sample_weights(cats, "table=2")
    with pytest.raises(ValueError, match="weight 0"):
        sample_weights(cats, "laptop=0,door=0,oven=0")
    with pytest.raises(ValueError, match="lacks: oven"):  # checked against the real split before any step
        train(
            tiny_data,
            tmp_path / "run",
            TINY,
            TrainConfig(steps=1, batch_size=2, category_weights="oven=2"),
            progress=False,
        )
    best = train(
        tiny_data,
        tmp_path / "run",
        TINY,
        TrainConfig(steps=2, batch_size=2, eval_samples=4, category_weights="door=0"),
        progress=False,
    )
    assert load_checkpoint(best)[1]["train_config"]["category_weights"] == "door=0"


def test_fine_tuning_keeps_the_checkpoint_architecture(tiny_data, tmp_path):
    tcfg = TrainConfig(steps=1, batch_size=2, eval_samples=4)
    first = train(tiny_data, tmp_path / "a", TINY, tcfg, progress=False)
    second = train(tiny_data, tmp_path / "b", replace(TINY, sa1_k=4), tcfg, init_from=first, progress=False)
    assert load_checkpoint(second)[0].cfg == TINY


def test_validation_spreads_over_the_split():
    # splits are stored category by category; the first n samples would all be one category
    assert spread(1280, 8).tolist() == [0, 183, 365, 548, 731, 914, 1096, 1279]
    assert spread(3, 8).tolist() == [0, 1, 2]
    assert spread(5, 1).tolist() == [0]


def test_ddp_two_processes_agree(tiny_data, tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node=2",
        "-m",
        "partmotion_core.apps.train",
        "--data",
        str(tiny_data),
        "--out",
        str(tmp_path / "ddp"),
        "--steps",
        "3",
        "--batch-size",
        "2",
        "--eval-every",
        "3",
        "--eval-samples",
        "2",
        "--threads",
        "1",
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    last = json.loads((tmp_path / "ddp" / "log.json").read_text())[-1]
    assert last["world_size"] == 2 and last["ranks_agree"] is True


def test_predictor_api_and_errors(tmp_path):
    torch.manual_seed(0)
    model = PartMotionModel(TINY)
    save_checkpoint(
        tmp_path / "p.pt",
        model,
        TrainConfig(),
        {"spec": {}, "categories": [], "n_joints": 3},
        1,
        None,
        {},
        0.0,
    )
    p = Predictor.load(tmp_path / "p.pt")
    rng = np.random.default_rng(0)
    c1 = rng.random((5000, 3)) * [2, 1, 1] + [3, 0, 0]  # metres, far from the origin
    c2 = c1 + 0.01
    state = p.encode(c1, 0.1, c2, 0.6)
    out = p.predict(state, [0.2, 0.4, 0.9])
    assert out.shape == (3, 5000, 3)
    # an untrained decoder is the identity, in the input frame
    np.testing.assert_allclose(out[0], c1, atol=1e-5)
    assert p.predict(state, 0.3).shape == (1, 5000, 3)
    two = p.encode(c1, [0.1, 0.0], c2, [0.5, 0.2], prismatic=[False, True])
    assert p.predict(two, [[0.2, 0.1]]).shape == (1, 5000, 3)
    bad = c1.copy()
    bad[3, 1] = np.nan
    errors = [
        (lambda: p.encode(bad, 0.1, c2, 0.6), "NaN"),
        (lambda: p.encode(c1[:10], 0.1, c2, 0.6), "at least 64"),
        (lambda: p.encode(c1, 0.5, c2, 0.5), "pose1 equals pose2"),
        (lambda: p.encode(c1[:, :2], 0.1, c2, 0.6), "shape"),
        (lambda: p.encode(c1, [0.1, 0.2], c2, 0.6), "joints"),
        (lambda: p.encode(c1, [0.1] * 4, c2, [0.2] * 4), "at most 3 joints"),
        (lambda: p.predict(state, [[0.1, 0.2]]), r"\(Q, 1\)"),
        (lambda: p.predict(two, [0.1, 0.2, 0.3]), r"\(Q, 2\)"),
        (lambda: p.predict(state, [np.inf]), "NaN or infinite"),
        (lambda: Predictor.load(tmp_path / "none.pt"), "does not exist"),
        (lambda: p.encode(c1, 1e300, c2, 0.6), "beyond ±100"),
        (lambda: p.encode(c1, 0.1, c1 * 5, 0.6), "differ by more than 3 times"),
        (lambda: p.encode(c1, 0.1, c1 + 100.0, 0.6), "do not overlap"),
        (lambda: check_reach(np.full((1, 5, 3), np.nan), c1), "not finite"),
        (lambda: check_reach(c1[None] + 1e4, c1), "more than 2 times its size"),
    ]
    for call, match in errors:
        with pytest.raises((ValueError, FileNotFoundError), match=match):
            call()
    assert p.predict(p.encode(c1, [0.1, 0.3], c2, [0.5, 0.3]), [[0.2, 0.9]]).shape == (1, 5000, 3)


def test_paper_preset_builds_and_runs():
    from partmotion_core.model import PRESETS

    cfg = PRESETS["paper"]
    assert cfg.grid == 32 and cfg.sa2_points == 128
    model = PartMotionModel(cfg).eval()
    p1, ph1, p2, ph2, ph3, mask = batch(b=1, n=512)
    with torch.no_grad():
        enc = model.encode(p1, ph1, p2, ph2, mask)
        assert enc.grid.shape[2:] == (32, 32, 32)
        assert model.decode(enc, p1, ph3).shape == (1, 512, 3)


def test_eval_cli_report(tiny_data, tmp_path):
    from partmotion_core.apps.evaluate import main as eval_main

    model = PartMotionModel(TINY)  # untrained: the decoder starts at the identity
    save_checkpoint(
        tmp_path / "m.pt",
        model,
        TrainConfig(),
        {"spec": {}, "categories": [], "n_joints": 3},
        1,
        None,
        {},
        0.0,
    )
    out = tmp_path / "r.json"
    assert (
        eval_main(
            [
                "--checkpoint",
                str(tmp_path / "m.pt"),
                "--data",
                str(tiny_data),
                "--out",
                str(out),
                "--per-category",
                "2",
                "--refine-steps",
                "3",
                "--figure",
                str(tmp_path / "f.png"),
            ]
        )
        == 0
    )
    report = json.loads(out.read_text())
    assert set(report["per_category"]) == {"laptop", "door"} and report["overall"]["samples"] == 4
    r = report["overall"]
    assert r["model"]["epe_moving"] == pytest.approx(r["identity"]["epe_moving"], rel=1e-5)
    assert r["hybrid"]["epe_moving"] is not None  # the fit runs from an untrained model's (empty) screws
    assert r["emd_floor"] > 0 and r["screw-fit"]["epe_moving"] < r["identity"]["epe_moving"]
    assert r["model + refine"]["epe_moving"] != r["model"]["epe_moving"]  # three steps moved the identity
    assert (tmp_path / "f.png").stat().st_size > 10_000
    assert eval_main(["--checkpoint", str(tmp_path / "none.pt"), "--data", str(tiny_data)]) == 1
    assert (
        eval_main(["--checkpoint", str(tmp_path / "m.pt"), "--data", str(tiny_data), "--refine-steps", "-1"])
        == 1
    )
