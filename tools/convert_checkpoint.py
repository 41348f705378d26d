"""Carry a checkpoint into a newer architecture option, for fine-tuning with `--init-from`.

  python tools/convert_checkpoint.py OLD.pt NEW.pt \
      [--signed-cues] [--rotation-cues] [--decoder-cues] [--observed-screw]

--signed-cues, --rotation-cues: the new input columns of the first set-abstraction layer start at
  zero, so the widened model computes exactly what the old one did until fine-tuning teaches it to
  use them. (Signed cues go in before rotation cues: add both at once to a model with neither.)
--decoder-cues: likewise for the decoder's first layer, which gains I1's cues and position.
--observed-screw: the same weights, with the screw decoder's outputs read as the motion from φ1
  to φ2 (ModelConfig.observed_screw); fine-tuning re-learns their scale.
This is how the shipped checkpoint was carried from one option to the next (TRAINING_CARD.md).
"""

import argparse
from dataclasses import replace

import torch

from partmotion_core.apps.train import TrainConfig
from partmotion_core.checkpoint import load_checkpoint, save_checkpoint
from partmotion_core.model import PartMotionModel


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old")
    p.add_argument("new")
    p.add_argument("--signed-cues", action="store_true")
    p.add_argument("--rotation-cues", action="store_true")
    p.add_argument("--decoder-cues", action="store_true")
    p.add_argument("--observed-screw", action="store_true")
    args = p.parse_args()
    old, ckpt = load_checkpoint(args.old)
    options = ("signed_cues", "rotation_cues", "decoder_cues", "observed_screw")
    for option in options:
        if getattr(args, option) and getattr(old.cfg, option):
            raise SystemExit(f"{args.old} already has {option}")
    # New columns are appended at the end of a layer's input, so they must be the last columns of
    # the new layout: signed cues come before rotation cues, and the decoder's cue block before its
    # position columns.
    if args.signed_cues and old.cfg.rotation_cues:
        raise SystemExit("signed cues go in before rotation cues; this checkpoint has rotation cues already")
    if (args.signed_cues or args.rotation_cues) and old.cfg.decoder_cues:
        raise SystemExit("cues go in before decoder cues; this checkpoint's decoder reads its cues already")
    cfg = replace(old.cfg, **{o: getattr(old.cfg, o) or getattr(args, o) for o in options})
    new = PartMotionModel(cfg)
    state = old.state_dict()
    for key, value in new.state_dict().items():
        if state[key].shape != value.shape:
            # a first layer (set abstraction 1, the decoder): more input columns
            widened = torch.zeros_like(value)
            widened[:, : state[key].shape[1]] = state[key]
            state[key] = widened
    new.load_state_dict(state)
    manifest = {k: ckpt["data"][k] for k in ("spec", "categories", "n_joints")}
    save_checkpoint(
        args.new,
        new,
        TrainConfig(**ckpt["train_config"]),
        manifest,
        ckpt["step"],
        None,
        ckpt["metrics"],
        ckpt["wall_s"],
    )
    print(f"wrote {args.new}")


if __name__ == "__main__":
    main()
