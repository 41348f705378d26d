"""partmotion-eval: per-category metrics of a checkpoint (and baselines) on a dataset split.

  partmotion-eval --checkpoint RUN/best.pt --data DIR --out report.json [--ablation NONIR/best.pt]

Every method on the same samples: hybrid (the node's default: the model's decoded screws
finished by the articulation fit), the model alone (its encoder sees `points` random points of
I1 and I2, the decoder moves every point of I1 to φ3), the screw fit (the classical search
finished by the same fit; --no-baseline skips it) and the identity. Reported ×100 in the canonical frame: EMD beside its sampling floor (EMD
between two independent samplings at φ3: the true I1 moved to φ3 against I3), CD, EPE over all
points and over the moving part, PAE (revolute, degrees) and PTE (prismatic translation error).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tqdm import tqdm

from .checkpoint import load_checkpoint
from .data.dataset import load_split, read_manifest
from .data.render import prediction_sheet
from .metrics import emd, sample_metrics
from .model import PartMotionModel
from .predictor import HybridPredictor, Predictor, ScrewFitPredictor
from .refine import RefineConfig, refine_decoder

METRICS = ("emd", "cd", "epe", "epe_moving", "pae", "pte")
Method = Callable[[dict[str, np.ndarray], int], np.ndarray]  # (data, sample index) -> predicted I1 at φ3


def select(data: dict[str, np.ndarray], per_category: int | None, seed: int = 0) -> dict[str, np.ndarray]:
    """At most `per_category` samples of each category (a fixed random choice)."""
    if per_category is None:
        return data
    rng = np.random.default_rng(seed)
    keep = []
    for c in np.unique(data["category"]):
        idx = np.flatnonzero(data["category"] == c)
        keep += sorted(rng.choice(idx, size=min(per_category, len(idx)), replace=False).tolist())
    keep = np.array(sorted(keep))
    return {k: v[keep] for k, v in data.items()}


def first_per_category(data: dict[str, np.ndarray]) -> list[int]:
    """The index of the first sample of each category, in sample order (one row per category in figures)."""
    return sorted(np.unique(data["category"], return_index=True)[1].tolist())


def model_method(model: PartMotionModel, device: str = "cpu", seed: int = 0,
                 refine: RefineConfig | None = None) -> Method:
    """The model on the sample's frames; with `refine`, its decoder first fitted to the second frame."""
    n_joints = model.cfg.n_joints

    def pad(x, fill=0.0):
        return np.concatenate([x, np.full(n_joints - len(x), fill, dtype=x.dtype)])

    @torch.no_grad()
    def predict(data, i):
        model.eval()
        rng = np.random.default_rng([seed, i])
        n = data["points1"].shape[1]
        take = min(model.cfg.points, n)
        s1, s2 = rng.permutation(n)[:take], rng.permutation(n)[:take]
        t = lambda x: torch.as_tensor(x, device=device).unsqueeze(0)  # noqa: E731
        mask = t(pad(data["joint_mask"][i], False))
        enc = model.encode(t(data["points1"][i][s1]), t(pad(data["pose1"][i])), t(data["points2"][i][s2]), t(pad(data["pose2"][i])), mask)
        x1 = t(data["points1"][i])
        decoder = None if refine is None else refine_decoder(model, enc, model.query(enc, x1), x1, t(data["points2"][i]), refine, seed=i)
        return model.decode(enc, x1, t(pad(data["pose3"][i])), decoder)[0].cpu().numpy()

    return predict


def identity_method(data, i) -> np.ndarray:
    return data["points1"][i]


def predictor_method(predictor) -> Method:
    """Any method of load_predictor on the sample's two frames, through its encode/predict calls."""

    def predict(data, i):
        j = int(data["joint_mask"][i].sum())
        state = predictor.encode(data["points1"][i], data["pose1"][i][:j], data["points2"][i], data["pose2"][i][:j],
                                 prismatic=data["joint_type"][i][:j] == 1, seed=i)
        return predictor.predict(state, data["pose3"][i][None, :j])[0]

    return predict


def evaluate(data: dict[str, np.ndarray], methods: dict[str, Method], with_emd: bool = True,
             progress: bool = True) -> dict:
    """Per-category and overall means (×100) of every metric for every method, plus the floor."""
    n = len(data["points1"])
    rows: dict[str, list[dict]] = {m: [] for m in methods}
    floor = []
    for i in tqdm(range(n), desc="evaluate", disable=not progress):
        keys = ("points1", "points3", "target1", "labels1", "joint_type", "joint_axis", "pose1", "pose3", "joint_mask", "joint_rate")
        args = {k: data[k][i] for k in keys if k in data}
        for name, method in methods.items():
            rows[name].append(sample_metrics(pred=method(data, i), with_emd=with_emd, **args))
        if with_emd:
            floor.append(emd(args["target1"], args["points3"]))
    categories = data["category"]

    def summarise(select_rows):
        out = {}
        for name in methods:
            vals = [r for r, s in zip(rows[name], select_rows) if s]
            out[name] = {m: float(np.nanmean([v.get(m, np.nan) for v in vals]) * (100 if m != "pae" else 1))
                         if any(np.isfinite(v.get(m, np.nan)) for v in vals) else None for m in METRICS}
        if with_emd:
            out["emd_floor"] = float(np.mean([f for f, s in zip(floor, select_rows) if s]) * 100)
        out["samples"] = int(np.sum(select_rows))
        return out

    report = {"per_category": {str(c): summarise(categories == c) for c in np.unique(categories)},
              "overall": summarise(np.ones(n, dtype=bool))}
    return report


def format_report(report: dict) -> str:
    lines = []
    for group, r in list(report["per_category"].items()) + [("overall", report["overall"])]:
        floor = r.get("emd_floor")
        lines.append(f"\n### {group} ({r['samples']} samples" + (f", EMD floor {floor:.2f})" if floor is not None else ")"))
        lines.append("| method | EMD | CD | EPE | EPE moving | PAE ° | PTE |")
        lines.append("| --- | --- | --- | --- | --- | --- | --- |")
        for name, m in r.items():
            if not isinstance(m, dict):
                continue
            cell = lambda k: "-" if m.get(k) is None else f"{m[k]:.2f}"  # noqa: E731
            lines.append(f"| {name} | {cell('emd')} | {cell('cd')} | {cell('epe')} | {cell('epe_moving')} | {cell('pae')} | {cell('pte')} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-eval", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, type=Path)
    p.add_argument("--ablation", type=Path, default=None, help="a w/o-NIR checkpoint to report beside")
    p.add_argument("--data", required=True, type=Path)
    p.add_argument("--split", default="test")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--per-category", type=int, default=None, help="evaluate at most this many samples per category")
    p.add_argument("--no-emd", action="store_true", help="skip the exact EMD (slow for large clouds)")
    p.add_argument("--no-baseline", action="store_true", help="skip the classical screw fit (slow: seconds per sample)")
    p.add_argument("--refine-steps", type=int, default=0,
                   help="also report the model with its decoder fitted to each pair's second frame (this many steps)")
    p.add_argument("--figure", type=Path, default=None, help="PNG of one sample per category: inputs, predictions, truth")
    args = p.parse_args(argv)
    try:
        if args.per_category is not None and args.per_category < 1:
            raise ValueError("--per-category must be positive")
        read_manifest(args.data)
        data = select(load_split(args.data, args.split), args.per_category)
        if not data:
            raise ValueError(f"split '{args.split}' of {args.data} is empty")
        model, ckpt = load_checkpoint(args.checkpoint)
        units_known = read_manifest(args.data)["spec"]["sample"].get("pose_units", "joint") == "joint"
        methods: dict[str, Method] = {
            "hybrid": predictor_method(HybridPredictor(Predictor(model, ckpt), units_known)),
            "model": model_method(model)}
        if args.refine_steps:
            methods["model + refine"] = model_method(model, refine=RefineConfig(steps=args.refine_steps))
        if args.ablation is not None:
            methods["w/o NIR"] = model_method(load_checkpoint(args.ablation)[0])
        if not args.no_baseline:
            methods["screw-fit"] = predictor_method(ScrewFitPredictor(units_known))
        methods["identity"] = identity_method
        report = evaluate(data, methods, with_emd=not args.no_emd)
    except (ValueError, FileNotFoundError) as e:
        print(f"partmotion-eval: error: {e}", file=sys.stderr)
        return 1
    if args.figure is not None:
        rows = first_per_category(data)
        preds = {name: np.stack([m(data, i) for i in rows]) for name, m in methods.items() if name != "identity"}
        prediction_sheet(data, preds, args.figure, rows)
    print(format_report(report))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
