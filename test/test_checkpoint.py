"""Checkpoints: a round trip gives the same model, other files are refused, and a format-1
checkpoint is carried over by tools/convert_checkpoint.py to the same outputs."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from partmotion_core.apps.train import TrainConfig
from partmotion_core.checkpoint import FORMAT, load_checkpoint, save_checkpoint
from partmotion_core.model import ModelConfig, PartMotionModel

CONVERT = Path(__file__).resolve().parents[1] / "tools" / "convert_checkpoint.py"
CFG = ModelConfig(points=256)
MANIFEST = {"spec": {}, "categories": ["door"], "n_joints": 3}


@pytest.fixture
def model():
    """The default architecture with a decoder that moves points (an untrained one is the identity)."""
    torch.manual_seed(0)
    m = PartMotionModel(CFG).eval()
    for p in m.decoder.net[-1].parameters():
        torch.nn.init.normal_(p, std=0.5)
    return m


def inputs():
    g = torch.Generator().manual_seed(1)
    p1 = torch.rand(2, 256, 3, generator=g) - 0.5
    p2 = p1 + 0.05 * torch.rand(2, 256, 3, generator=g)
    poses = [torch.rand(2, 3, generator=g) for _ in range(3)]
    mask = torch.tensor([[True, False, False], [True, True, False]])
    return p1, poses[0], p2, poses[1], poses[2], mask


def test_checkpoint_roundtrip_gives_the_same_outputs(tmp_path, model):
    save_checkpoint(tmp_path / "c.pt", model, TrainConfig(), MANIFEST, 7, None, {}, 1.0)
    loaded, ckpt = load_checkpoint(tmp_path / "c.pt")
    assert ckpt["step"] == 7 and ckpt["format"] == FORMAT and loaded.cfg == model.cfg
    with torch.no_grad():
        assert torch.equal(model(*inputs()), loaded.eval()(*inputs()))
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable PartMotion checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")


def format_1(model: PartMotionModel, **options) -> dict:
    """What format 1 saved for this model: every option, the old layer names, the training loss."""
    fixed = {
        "transform": "screw",
        "motion_cues": True,
        "signed_cues": True,
        "rotation_cues": True,
        "decoder_cues": True,
        "moving_cues": True,
        "observed_screw": False,
    }
    renamed = {"propagate.to_level1.": "propagate.fp2.", "propagate.to_points.": "propagate.fp1."}
    state = {}
    for key, value in model.state_dict().items():
        for new, old in renamed.items():
            key = key.replace(new, old)
        state[key] = value
    return {
        "format": "partmotion-checkpoint-1",
        "model_config": {**model.cfg.to_dict(), **fixed, **options},
        "train_config": {**TrainConfig().__dict__, "loss": "epe+screw", "emd_points": 512},
        "data": MANIFEST,
        "step": 3,
        "wall_s": 1.0,
        "metrics": {},
        "model": state,
        "optimizer": None,
        "torch": str(torch.__version__),
    }


def convert(old: Path, new: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CONVERT), str(old), str(new)], capture_output=True, text=True)


def test_a_format_1_checkpoint_converts_to_the_same_outputs(tmp_path, model):
    torch.save(format_1(model), tmp_path / "old.pt")
    with pytest.raises(ValueError, match="convert_checkpoint.py"):  # the loader says how to carry it over
        load_checkpoint(tmp_path / "old.pt")
    done = convert(tmp_path / "old.pt", tmp_path / "new.pt")
    assert done.returncode == 0, done.stderr
    loaded, ckpt = load_checkpoint(tmp_path / "new.pt")
    assert ckpt["converted_from"] == "partmotion-checkpoint-1" and loaded.cfg == CFG
    assert TrainConfig(**ckpt["train_config"]) == TrainConfig()
    with torch.no_grad():
        assert torch.equal(model(*inputs()), loaded.eval()(*inputs()))
    again = convert(tmp_path / "new.pt", tmp_path / "again.pt")
    assert again.returncode == 1 and "already" in again.stderr


@pytest.mark.parametrize(
    "options,message",
    [({"observed_screw": True}, "observed_screw=True"), ({"transform": "affine"}, "transform='affine'")],
)
def test_a_format_1_model_this_version_cannot_hold_is_refused(tmp_path, model, options, message):
    torch.save(format_1(model, **options), tmp_path / "old.pt")
    done = convert(tmp_path / "old.pt", tmp_path / "new.pt")
    assert done.returncode == 1 and message in done.stderr and not (tmp_path / "new.pt").exists()
    assert "Traceback" not in done.stderr
