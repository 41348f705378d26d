"""The model's pieces, each against its formula or a case with a known answer, and the whole
model's shapes."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from partmotion_core.model import (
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
from partmotion_core.rigid import rotation_about


def batch(b=2, n=128, j=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    p1 = torch.rand(b, n, 3, generator=g) - 0.5
    p2 = torch.rand(b, n, 3, generator=g) - 0.5
    poses = [torch.rand(b, j, generator=g) for _ in range(3)]
    mask = torch.tensor([[True] + [False] * (j - 1)] * b)
    return p1, poses[0], p2, poses[1], poses[2], mask


@pytest.mark.parametrize("use_grid", [True, False])
def test_shapes_and_rigidity(use_grid, tiny):
    torch.manual_seed(0)
    model = PartMotionModel(replace(tiny, use_grid=use_grid))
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


def test_untrained_decoder_starts_at_identity(tiny):
    model = PartMotionModel(tiny)
    p1, ph1, p2, ph2, ph3, mask = batch()
    assert torch.allclose(model(p1, ph1, p2, ph2, ph3, mask), p1, atol=1e-6)


def test_screw_decoder_is_the_closed_form_joint_motion(screw_decoder):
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


def test_decoder_moves_50k_points(tiny):
    model = PartMotionModel(tiny).eval()
    p1, ph1, p2, ph2, ph3, mask = batch(b=1)
    with torch.no_grad():
        enc = model.encode(p1, ph1, p2, ph2, mask)
        dense = torch.rand(1, 50_000, 3) - 0.5
        out = model.decode(enc, dense, ph3)
    assert out.shape == (1, 50_000, 3) and torch.isfinite(out).all()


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
