"""Training: the loss falls, the screw targets agree with the data, logs, checkpoints, resume,
fine-tuning, category weights, DDP."""

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from partmotion_core.apps.train import (
    TrainConfig,
    parse_category_weights,
    sample_weights,
    spread,
    train,
    training_loss,
)
from partmotion_core.checkpoint import load_checkpoint
from partmotion_core.data.dataset import DatasetSpec, generate
from partmotion_core.data.observe import ObservationConfig
from partmotion_core.data.samples import SampleConfig
from partmotion_core.model import PartMotionModel, screw_scale


def test_training_lowers_the_loss_on_a_fixed_batch(tiny_data, tiny):
    from partmotion_core.apps.train import Batches
    from partmotion_core.data.dataset import load_split

    torch.manual_seed(0)
    model = PartMotionModel(tiny)
    b = Batches(load_split(tiny_data, "train"), tiny.n_joints)
    gen = torch.Generator().manual_seed(0)
    fixed = b.get(torch.arange(4), tiny.points, gen)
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
    from partmotion_core.model import MotionDecoder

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


def test_train_on_two_datasets_together(tiny_data, tmp_path, tiny):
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
    best = train([tiny_data, tmp_path / "cab"], tmp_path / "run", tiny, tcfg, progress=False)
    _, ckpt = load_checkpoint(best)
    assert ckpt["data"]["categories"] == ["cabinet", "door", "laptop"] and len(ckpt["data"]["specs"]) == 2
    assert ckpt["data"]["specs"][1]["sample"]["move"] == "one"


def test_train_writes_logs_and_checkpoints_and_resumes(tiny_data, tmp_path, tiny):
    tcfg = TrainConfig(steps=4, batch_size=2, eval_every=2, eval_samples=4)
    best = train(tiny_data, tmp_path / "run", tiny, tcfg, progress=False)
    assert best.is_file()
    for name in ("last.pt", "log.csv", "log.json", "curves.png"):
        assert (tmp_path / "run" / name).is_file()
    rows = json.loads((tmp_path / "run" / "log.json").read_text())
    assert [r["step"] for r in rows] == [1, 2, 3, 4] and "val_epe_moving" in rows[1]
    train(tiny_data, tmp_path / "run", tiny, replace(tcfg, steps=6), resume=True, progress=False)
    assert [r["step"] for r in json.loads((tmp_path / "run" / "log.json").read_text())] == [1, 2, 3, 4, 5, 6]


def test_category_weights_parse_and_weigh_the_draws(tiny_data, tmp_path, tiny):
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
            tiny,
            TrainConfig(steps=1, batch_size=2, category_weights="oven=2"),
            progress=False,
        )
    best = train(
        tiny_data,
        tmp_path / "run",
        tiny,
        TrainConfig(steps=2, batch_size=2, eval_samples=4, category_weights="door=0"),
        progress=False,
    )
    assert load_checkpoint(best)[1]["train_config"]["category_weights"] == "door=0"


def test_fine_tuning_keeps_the_checkpoint_architecture(tiny_data, tmp_path, tiny):
    tcfg = TrainConfig(steps=1, batch_size=2, eval_samples=4)
    first = train(tiny_data, tmp_path / "a", tiny, tcfg, progress=False)
    second = train(tiny_data, tmp_path / "b", replace(tiny, sa1_k=4), tcfg, init_from=first, progress=False)
    assert load_checkpoint(second)[0].cfg == tiny


def test_validation_spreads_over_the_split():
    # splits are stored category by category; the first n samples would all be one category
    assert spread(1280, 8).tolist() == [0, 183, 365, 548, 731, 914, 1096, 1279]
    assert spread(3, 8).tolist() == [0, 1, 2]
    assert spread(5, 1).tolist() == [0]


def test_ddp_two_processes_agree(tiny_data, tmp_path):
    # a rank killed by a signal prints its Python stack (faulthandler) into its own log
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONFAULTHANDLER="1")
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node=2",
        "--log-dir",
        str(tmp_path / "logs"),
        "--redirects",
        "3",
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
    # each rank's own output (torchrun's summary alone does not say why a rank died)
    ranks = "".join(
        f"\n--- {f.relative_to(tmp_path)} ---\n{f.read_text()[-1500:]}"
        for f in sorted((tmp_path / "logs").rglob("*.log"))
    )
    assert r.returncode == 0, r.stderr[-1500:] + ranks
    last = json.loads((tmp_path / "ddp" / "log.json").read_text())[-1]
    assert last["world_size"] == 2 and last["ranks_agree"] is True
