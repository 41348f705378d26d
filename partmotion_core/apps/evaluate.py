"""partmotion-eval: per-category metrics of a checkpoint (and baselines) on a dataset split.

  partmotion-eval --checkpoint RUN/best.pt --data DIR --out report.json [--ablation NONIR/best.pt]

Every method on the same samples: hybrid (the node's default: the model's decoded screws finished
by the articulation fit), the model alone (its encoder sees `points` random points of I1 and I2,
the decoder moves every point of I1 to φ3), the screw fit (the classical search finished by the
same fit) and the identity; --methods picks among the first three. Reported ×100 in the canonical frame: EMD
beside its sampling floor (EMD between two independent samplings at φ3: the true I1 moved to φ3
against I3), CD, EPE over all points and over the moving part, PAE (revolute, degrees) and PTE
(prismatic translation error), the moving-part EPE over the identity's (×identity) and the
static-point error (mean displacement of the points that did not move: a robot plans around them).
Beside them, for the methods that give joints (all of load_predictor's), the joints against the
truth (metrics.py): the median axis error (degrees), the median pivot distance from the true axis
line (×100), the median slide direction error (degrees), the mean moving-part IoU and the share
of joints whose type is right; with several joints moving, the same per joint index. A method
that refuses a sample (more joints than it takes) is counted under `refused`. --types-unknown
tells the fits no joint types. A set of at most 24 objects (the real ones) is also reported per
object: a rule is judged object by object. --pose-noise tells the methods noisy φ1, φ2 and adds
the told-pose floor: what a perfect fit told those poses still gets wrong.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from partmotion_core.apps.figures import camera_figure, several_joints_figure
from partmotion_core.data.dataset import load_split, read_manifest
from partmotion_core.data.render import prediction_sheet
from partmotion_core.evaluation import (
    EvalMethod,
    camera_moved,
    evaluate,
    first_per_category,
    identity_method,
    most_joints_per_category,
    predictor_method,
    select,
    told_pose_floor,
    with_told_poses,
)
from partmotion_core.fit.refine import RefineConfig
from partmotion_core.fit.registration import CAMERA_MODES, CameraConfig
from partmotion_core.predictor import DEFAULT_CHECKPOINT, METHODS, load_predictor
from partmotion_core.provenance import checkpoint_id, code_version
from partmotion_core.report import format_report


def _figure_arguments(p: argparse.ArgumentParser) -> None:
    """The figures partmotion-eval may draw beside its tables."""
    p.add_argument(
        "--figure", type=Path, default=None, help="PNG of one sample per category: inputs, predictions, truth"
    )
    p.add_argument(
        "--joints-figure",
        type=Path,
        default=None,
        help="PNG of the parts and axes the first fit method found beside the true ones, per category "
        "the first sample with the most joints moving (two or more)",
    )
    p.add_argument(
        "--camera-figure",
        type=Path,
        default=None,
        help="PNG of up to four samples whose camera moved: the frames as seen, registered, and the "
        "first method's prediction",
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="partmotion-eval", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=None, help="the model's (default: the shipped one)")
    p.add_argument("--ablation", type=Path, default=None, help="a w/o-NIR checkpoint to report beside")
    p.add_argument("--data", required=True, type=Path)
    p.add_argument("--split", default="test")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument(
        "--per-category", type=int, default=None, help="evaluate at most this many samples per category"
    )
    p.add_argument("--no-emd", action="store_true", help="skip the exact EMD (slow for large clouds)")
    p.add_argument(
        "--methods",
        nargs="+",
        choices=METHODS,
        default=list(METHODS),
        help="the methods to report beside the identity (the screw fit takes seconds per sample)",
    )
    p.add_argument(
        "--refine-steps",
        type=int,
        default=0,
        help="also report the model with its decoder fitted to each pair's second frame (this many steps)",
    )
    _figure_arguments(p)
    p.add_argument(
        "--pose-noise",
        type=float,
        default=0.0,
        help="tell the methods φ1, φ2 with Gaussian noise of this σ (rad or m); the truth keeps its own",
    )
    p.add_argument(
        "--types-unknown",
        action="store_true",
        help="tell the fits no joint types (they find them); the model alone is still told",
    )
    p.add_argument(
        "--pose-sigma",
        type=float,
        default=0.0,
        help="the fits' stated noise of the told poses (load_predictor's pose_sigma); 0: taken as exact",
    )
    p.add_argument(
        "--camera",
        choices=CAMERA_MODES,
        default="auto",
        help="auto: the methods register the static body (the sensor may have moved); still: the "
        "frames are taken as one sensor frame",
    )
    return p


def _methods(args: argparse.Namespace, fits: dict, camera: CameraConfig) -> dict[str, EvalMethod]:
    """The methods --methods names (and the refined model, the ablation and the told-pose floor
    where asked), beside the identity."""
    typed = not args.types_unknown
    methods: dict[str, EvalMethod] = {}
    if "hybrid" in args.methods:
        methods["hybrid"] = predictor_method(load_predictor("hybrid", args.checkpoint, **fits), typed)
    if "model" in args.methods:
        methods["model"] = predictor_method(load_predictor("model", args.checkpoint, camera=camera))
    if args.refine_steps:
        refine = RefineConfig(steps=args.refine_steps)
        methods["model + refine"] = predictor_method(load_predictor("model", args.checkpoint, refine=refine))
    if args.ablation is not None:
        methods["w/o NIR"] = predictor_method(load_predictor("model", args.ablation))
    if "screw-fit" in args.methods:
        methods["screw-fit"] = predictor_method(load_predictor("screw-fit", **fits), typed)
    methods["identity"] = identity_method
    if args.pose_noise:
        methods["told-pose floor"] = told_pose_floor
    return methods


def _check(args: argparse.Namespace) -> None:
    """ValueError with one sentence for arguments that do not go together."""
    if args.per_category is not None and args.per_category < 1:
        raise ValueError("--per-category must be positive")
    if not 0.0 <= args.pose_noise < 1.0:
        raise ValueError("--pose-noise must lie in 0 to 1 (rad or m)")
    if args.joints_figure is not None and not {"hybrid", "screw-fit"} & set(args.methods):
        raise ValueError("--joints-figure draws a fit's joints: name hybrid or screw-fit in --methods")


def _figures(args: argparse.Namespace, data: dict, methods: dict[str, EvalMethod], fits: dict) -> None:
    """The figures asked for: the prediction sheet, the joints found, the moved cameras."""
    if args.figure is not None:
        rows = first_per_category(data)
        preds = {}
        for name, m in methods.items():
            try:
                preds[name] = np.stack([m(data, i).points for i in rows])
            except ValueError:  # a method that refuses a row (too many joints) is left out of the figure
                continue
        prediction_sheet(data, {k: v for k, v in preds.items() if k != "identity"}, args.figure, rows)
    if args.joints_figure is not None:
        fit = methods["hybrid"] if "hybrid" in methods else methods["screw-fit"]
        several_joints_figure(fit, data, most_joints_per_category(data), args.joints_figure)
    if args.camera_figure is not None:
        name = args.methods[0]
        first = (
            load_predictor("model", args.checkpoint, camera=fits["camera"])
            if name == "model"
            else load_predictor(name, None if name == "screw-fit" else args.checkpoint, **fits)
        )
        moved = [i for i in range(len(data["points1"])) if camera_moved(data, i)][:4]
        camera_figure(first, data, moved, args.camera_figure)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        _check(args)
        manifest = read_manifest(args.data)
        data = select(load_split(args.data, args.split), args.per_category)
        if not data:
            raise ValueError(f"split '{args.split}' of {args.data} is empty")
        if args.pose_noise:
            data = with_told_poses(data, args.pose_noise)
        if args.joints_figure is not None and not most_joints_per_category(data):
            raise ValueError("--joints-figure needs a sample with two or more joints moving")
        if args.camera_figure is not None and not any(
            camera_moved(data, i) for i in range(len(data["points1"]))
        ):
            raise ValueError("--camera-figure needs samples whose camera moved")
        units_known = manifest["spec"]["sample"].get("pose_units", "joint") == "joint"
        camera = CameraConfig(args.camera)
        fits = dict(units_known=units_known, pose_sigma=args.pose_sigma, camera=camera)
        methods = _methods(args, fits, camera)
        report = evaluate(data, methods, with_emd=not args.no_emd)
        report["provenance"] = {
            "code": code_version(),
            "checkpoint": checkpoint_id(args.checkpoint or DEFAULT_CHECKPOINT),
            "arguments": sys.argv[1:] if argv is None else list(argv),
        }
    except (ValueError, FileNotFoundError) as e:
        print(f"partmotion-eval: error: {e}", file=sys.stderr)
        return 1
    _figures(args, data, methods, fits)
    print(format_report(report))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
