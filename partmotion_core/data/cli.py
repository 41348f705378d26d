"""partmotion-data: generate datasets and look at them.

  partmotion-data generate --out DIR --categories door oven --objects-per-category 20 \\
      --samples-per-object 10 --points 2048 --seed 0 \
      [--partial | --fixed-camera [--depth-noise M] [--depth-noise-model range]
      [--flying-pixels F]] [--clutter floor wall box gripper] [--camera-motion M DEG] \
      [--urdf PATH ...]
  partmotion-data render DIR --out sheet.png
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from partmotion_core.data.clutter import CLUTTER_KINDS, CLUTTER_SHARE
from partmotion_core.data.dataset import SPLITS, DatasetSpec, generate, load_split, read_manifest
from partmotion_core.data.observe import RANGE_NOISE, ObservationConfig
from partmotion_core.data.procedural import ALL_CATEGORIES, CATEGORIES
from partmotion_core.data.render import contact_sheet
from partmotion_core.data.samples import POSE_MODES, POSE_UNITS, SampleConfig


def camera_motion_argument(p: argparse.ArgumentParser, help: str) -> None:
    """--camera-motion METRES DEGREES, as the generators take it."""
    p.add_argument(
        "--camera-motion", nargs=2, type=float, default=[0.0, 0.0], metavar=("METRES", "DEGREES"), help=help
    )


def _sensor_arguments(g: argparse.ArgumentParser) -> None:
    """generate's options of how the sensor sees the object: single views, noise, clutter, motion."""
    g.add_argument("--partial", action="store_true", help="single-view clouds, a different camera per frame")
    g.add_argument(
        "--fixed-camera",
        action="store_true",
        help="single-view clouds from one camera for all frames of a sample (a robot standing still)",
    )
    g.add_argument(
        "--depth-noise",
        type=float,
        default=0.0,
        help="single views: Gaussian sigma (m) along the camera rays",
    )
    g.add_argument(
        "--depth-noise-model",
        choices=["fixed", "range"],
        default="fixed",
        help="single views: 'range' makes sigma grow with the square of the range, "
        f"sigma = a + {RANGE_NOISE[1]} * range^2 (a: --depth-noise, by default {RANGE_NOISE[0]} m)",
    )
    g.add_argument(
        "--flying-pixels",
        type=float,
        default=0.0,
        help="single views: fraction of points thrown between the two surfaces at depth edges",
    )
    g.add_argument(
        "--clutter",
        nargs="*",
        default=[],
        choices=CLUTTER_KINDS,
        metavar="KIND",
        help=f"static {', '.join(CLUTTER_KINDS[:3])} around the object and a gripper on the moving part "
        f"({round(100 * CLUTTER_SHARE)} %% of each cloud's points)",
    )
    camera_motion_argument(
        g,
        "the sensor moves by up to METRES and turns by DEGREES/2 to DEGREES between the first "
        "and the second frame; the second cloud is in its own frame (the truth in the first)",
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="partmotion-data", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="write a sharded dataset with manifest.json")
    g.add_argument("--out", required=True, type=Path)
    g.add_argument(
        "--categories",
        nargs="*",
        default=list(CATEGORIES),
        choices=ALL_CATEGORIES,
        metavar="CATEGORY",
        help="procedural categories, by default the paper's eight (none: URDF objects only); "
        "cabinet has up to nine parts: give it --move one",
    )
    g.add_argument("--objects-per-category", type=int, default=20)
    g.add_argument("--samples-per-object", type=int, default=10)
    g.add_argument("--points", type=int, default=2048)
    g.add_argument("--seed", type=int, default=0)
    _sensor_arguments(g)
    g.add_argument(
        "--noise", type=float, default=0.0, help="Gaussian sigma as a fraction of the object extent"
    )
    g.add_argument("--outliers", type=float, default=0.0, help="fraction of outlier points")
    g.add_argument(
        "--pose-mode", choices=POSE_MODES, default="any", help="where phi3 lies relative to phi1, phi2"
    )
    g.add_argument(
        "--pose-units",
        choices=POSE_UNITS,
        default="joint",
        help="phi in joint units (radians, metres scaled like the points) or as a fraction of each "
        "joint's range",
    )
    g.add_argument(
        "--move",
        choices=["all", "one"],
        default="all",
        help="all joints are phi, or one random joint moves per sample (objects with many joints)",
    )
    g.add_argument(
        "--holdout-categories",
        nargs="*",
        default=[],
        choices=ALL_CATEGORIES,
        metavar="CATEGORY",
        help="categories whose objects all go to the test split",
    )
    g.add_argument("--urdf", nargs="*", default=[], type=Path, help="URDF files to add as objects")
    g.add_argument("--urdf-split", choices=SPLITS, default="test")
    g.add_argument("--urdf-scale", type=float, default=1.0)
    g.add_argument("--workers", type=int, default=None)
    r = sub.add_parser("render", help="draw a contact sheet of I1, I2, I3 coloured by part")
    r.add_argument("dataset", type=Path)
    r.add_argument("--out", required=True, type=Path)
    r.add_argument("--split", choices=SPLITS, default="train")
    r.add_argument("--rows", type=int, default=8)
    return p


def _check_generate(args: argparse.Namespace) -> None:
    """ValueError (FileNotFoundError) with one sentence for generate's arguments that do not hold."""
    for path in args.urdf:
        if not path.is_file():
            raise FileNotFoundError(f"URDF {path} does not exist")
    if min(args.objects_per_category, args.samples_per_object, args.points) < 1:
        raise ValueError("object, sample and point counts must be positive")
    if args.depth_noise < 0 or args.noise < 0:
        raise ValueError("noise must not be negative")
    single = args.partial or args.fixed_camera
    if (args.depth_noise or args.depth_noise_model == "range" or args.flying_pixels) and not single:
        raise ValueError(
            "depth noise and flying pixels are for single views: add --partial or --fixed-camera"
        )
    if not 0 <= args.flying_pixels < 0.5:
        raise ValueError("--flying-pixels is a fraction of the points, from 0 to 0.5")
    metres, degrees = args.camera_motion
    if not (0 <= metres <= 2 and 0 <= degrees <= 90):
        raise ValueError("--camera-motion is a distance of 0 to 2 m and an angle of 0 to 90 degrees")
    if not args.categories and not args.holdout_categories and not args.urdf:
        raise ValueError("give procedural --categories (or --holdout-categories) or --urdf objects")


def _generate(args: argparse.Namespace) -> None:
    """The dataset generate's arguments ask for, written."""
    ranged = args.depth_noise_model == "range"
    spec = DatasetSpec(
        categories=args.categories,
        objects_per_category=args.objects_per_category,
        samples_per_object=args.samples_per_object,
        seed=args.seed,
        sample=SampleConfig(
            ObservationConfig(
                points=args.points,
                partial=args.partial or args.fixed_camera,
                fixed_camera=args.fixed_camera,
                depth_noise=args.depth_noise or (RANGE_NOISE[0] if ranged else 0.0),
                depth_noise_quadratic=RANGE_NOISE[1] if ranged else 0.0,
                flying_pixels=args.flying_pixels,
                clutter=tuple(dict.fromkeys(args.clutter)),
                noise=args.noise,
                outliers=args.outliers,
            ),
            pose_mode=args.pose_mode,
            move=args.move,
            pose_units=args.pose_units,
            camera_motion=tuple(args.camera_motion),
        ),
        holdout_categories=args.holdout_categories,
        urdf=[str(p) for p in args.urdf],
        urdf_split=args.urdf_split,
        urdf_scale=args.urdf_scale,
    )
    manifest = generate(args.out, spec, workers=args.workers)
    counts = ", ".join(f"{s} {manifest['splits'][s]['samples']}" for s in SPLITS)
    print(f"wrote {args.out}: {counts} samples of {args.points} points, J = {manifest['n_joints']}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    try:
        if args.command == "generate":
            _check_generate(args)
            _generate(args)
        else:
            read_manifest(args.dataset)
            data = load_split(args.dataset, args.split)
            if not data:
                raise ValueError(f"split '{args.split}' of {args.dataset} is empty")
            print(f"wrote {contact_sheet(data, args.out, rows=args.rows)}")
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"partmotion-data: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
