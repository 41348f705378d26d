"""Carry a checkpoint of an older format over to the one this version reads.

  python tools/convert_checkpoint.py OLD.pt NEW.pt

1 -> 2: ModelConfig lost the options no shipped model used (transform, motion_cues, signed_cues,
  rotation_cues, decoder_cues, moving_cues, observed_screw), so a format-1 checkpoint converts
  only if it had the values that are now the model (the screw decoder, every cue on, screws as
  rates); the feature propagation's fp2/fp1 are named to_level1/to_points; the training config
  loses loss and emd_points (one training loss is left: EPE + screw). The weights are unchanged,
  so the converted model computes exactly what the old one did.
"""

import argparse
import sys

import torch

from partmotion_core.checkpoint import FORMAT, read_checkpoint
from partmotion_core.model import ModelConfig, PartMotionModel

# format 1's options and the only values format 2 can hold
FORMAT_1_FIXED = {
    "transform": "screw",
    "motion_cues": True,
    "signed_cues": True,
    "rotation_cues": True,
    "decoder_cues": True,
    "moving_cues": True,
    "observed_screw": False,
}
FORMAT_1_RENAMED = {"propagate.fp2.": "propagate.to_level1.", "propagate.fp1.": "propagate.to_points."}


def from_format_1(ckpt: dict) -> dict:
    """Format 1 contents as format 2; ValueError naming the option a model of format 2 cannot hold."""
    config = dict(ckpt["model_config"])
    for option, value in FORMAT_1_FIXED.items():
        # absent: a checkpoint from before the option, which meant it off
        got = config.pop(option, False if option != "transform" else "screw")
        if got != value:
            raise ValueError(f"its model has {option}={got!r}; this version's model is {option}={value!r}")
    state = {}
    for key, weight in ckpt["model"].items():
        for old, new in FORMAT_1_RENAMED.items():
            key = key.replace(old, new)
        state[key] = weight
    train = {k: v for k, v in ckpt["train_config"].items() if k not in ("loss", "emd_points")}
    # the model must take the weights as they are
    PartMotionModel(ModelConfig.from_dict(config)).load_state_dict(state)
    return {
        **ckpt,
        "format": FORMAT,
        "model_config": config,
        "train_config": train,
        "model": state,
        "converted_from": ckpt["format"],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old")
    p.add_argument("new")
    args = p.parse_args(argv)
    try:
        ckpt = read_checkpoint(args.old)
        if ckpt["format"] == FORMAT:
            raise ValueError(f"it is {FORMAT} already")
        if ckpt["format"] != "partmotion-checkpoint-1":
            raise ValueError(f"its format {ckpt['format']} is not one this tool knows")
        torch.save(from_format_1(ckpt), args.new)
    except (ValueError, FileNotFoundError) as e:
        print(f"convert_checkpoint: cannot convert {args.old}: {e}", file=sys.stderr)
        return 1
    print(f"wrote {args.new} ({FORMAT})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
