"""Checkpoints that load alone: the config dataclasses travel inside, as plain dicts."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch

from partmotion_core.model import ModelConfig, PartMotionModel

FORMAT = "partmotion-checkpoint-1"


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


def load_checkpoint(path: str | Path, device: str = "cpu") -> tuple[PartMotionModel, dict]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        # Plain data only, no code runs; TorchVersion (a str) is allowed for early checkpoints.
        with torch.serialization.safe_globals([torch.torch_version.TorchVersion]):
            ckpt = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # torch raises several types for files that are not checkpoints
        raise ValueError(f"{path} is not a readable PartMotion checkpoint ({type(e).__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ValueError(f"{path} is not a PartMotion checkpoint")
    model = PartMotionModel(ModelConfig.from_dict(ckpt["model_config"])).to(device)
    model.load_state_dict(ckpt["model"])
    return model, ckpt
