"""Carry a checkpoint trained without signed motion cues into the signed-cue architecture.

  python tools/widen_checkpoint.py OLD.pt NEW.pt

The new input columns of the first set-abstraction layer start at zero, so the widened model
computes exactly what the old one did until fine-tuning (`partmotion-train --init-from NEW.pt`)
teaches it to use them. This is how the shipped checkpoint went from 1200 to 1800 steps.
"""
import sys
from dataclasses import replace

import torch

from partmotion_core.checkpoint import load_checkpoint, save_checkpoint
from partmotion_core.model import PartMotionModel
from partmotion_core.train import TrainConfig


def main(old_path: str, new_path: str) -> None:
    old, ckpt = load_checkpoint(old_path)
    if old.cfg.signed_cues:
        raise SystemExit(f"{old_path} already has signed motion cues")
    new = PartMotionModel(replace(old.cfg, signed_cues=True))
    state = old.state_dict()
    for key, value in new.state_dict().items():
        if state[key].shape != value.shape:  # the first layer of set abstraction 1: more input columns
            widened = torch.zeros_like(value)
            widened[:, : state[key].shape[1]] = state[key]
            state[key] = widened
    new.load_state_dict(state)
    manifest = {k: ckpt["data"][k] for k in ("spec", "categories", "n_joints")}
    save_checkpoint(new_path, new, TrainConfig(**ckpt["train_config"]), manifest, ckpt["step"], None, ckpt["metrics"], ckpt["wall_s"])
    print(f"wrote {new_path}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
