"""Checkpoints that load alone: the config dataclasses travel inside, as plain dicts."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch

from partmotion_core.model import ModelConfig, PartMotionModel

# 2: ModelConfig without the options no shipped model used, the propagation layers renamed, one
# training loss. tools/convert_checkpoint.py carries format 1 over.
FORMAT = "partmotion-checkpoint-2"


def save_checkpoint(
    path: Path,
    model: PartMotionModel,
    tcfg,
    manifest: dict,
    step: int,
    optimizer: torch.optim.Optimizer | None,
    metrics: dict,
    wall_s: float,
) -> None:
    """A checkpoint that loads alone: configs as plain dicts beside the weights."""
    torch.save(
        {
            "format": FORMAT,
            "model_config": model.cfg.to_dict(),
            "train_config": asdict(tcfg),
            "data": {k: manifest[k] for k in ("spec", "specs", "categories", "n_joints") if k in manifest},
            "step": step,
            "wall_s": wall_s,
            "metrics": metrics,
            "model": model.state_dict(),
            "optimizer": optimizer.state_dict() if optimizer is not None else None,
            "torch": str(torch.__version__),
        },
        path,
    )


def read_checkpoint(path: str | Path, device: str = "cpu") -> dict:
    """A checkpoint file's plain contents, of any format."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        # Plain data only, no code runs; TorchVersion (a str) is allowed for early checkpoints.
        with torch.serialization.safe_globals([torch.torch_version.TorchVersion]):
            ckpt = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # torch raises several types for files that are not checkpoints
        raise ValueError(f"{path} is not a readable PartMotion checkpoint ({type(e).__name__})") from None
    if not isinstance(ckpt, dict) or not str(ckpt.get("format", "")).startswith("partmotion-checkpoint-"):
        raise ValueError(f"{path} is not a PartMotion checkpoint")
    return ckpt


def load_checkpoint(path: str | Path, device: str = "cpu") -> tuple[PartMotionModel, dict]:
    """The model and the checkpoint's contents; ValueError for a file of another format."""
    ckpt = read_checkpoint(path, device)
    if ckpt["format"] != FORMAT:
        raise ValueError(
            f"{path} is a {ckpt['format']} file and this version reads {FORMAT}; carry it over with "
            f"`python tools/convert_checkpoint.py {path} NEW.pt`"
        )
    model = PartMotionModel(ModelConfig.from_dict(ckpt["model_config"])).to(device)
    model.load_state_dict(ckpt["model"])
    return model, ckpt
