"""partmotion-bag: record synthetic bags, inspect, play and score them.

partmotion-bag record-synthetic --out bags/door --category door --seed 0 [--partial] [--noise S]
partmotion-bag info BAG
partmotion-bag play BAG [--rate R] [--topics T ...]
partmotion-bag eval BAG [--model CKPT] [--out report.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path

from partmotion_core.data.cli import camera_motion_argument
from partmotion_core.data.procedural import ALL_CATEGORIES
from partmotion_ros.intake import MIN_POSE_DELTA, SYNC_TOLERANCE
from partmotion_ros.tools.bag.mcap import BagError, bag_info
from partmotion_ros.tools.bag.record import Recording, record_synthetic


def _record(args) -> int:
    # the record command's options are named for the Recording's fields
    given = {f.name: getattr(args, f.name) for f in fields(Recording) if hasattr(args, f.name)}
    rec = Recording(**given | {"camera_motion": tuple(args.camera_motion)})
    d = record_synthetic(args.out, rec, overwrite=args.overwrite)
    print(
        f"wrote {args.out}: {d['category']} instance {d['instance']}, joints {', '.join(d['joint_names'])}, "
        f"{rec.frames} clouds, {len(d['query_poses'])} ground-truth queries"
    )
    return 0


def _info(args) -> int:
    info = bag_info(args.bag)
    print(f"bag:      {info.path}\nduration: {info.duration_s:.3f} s\nmessages: {info.message_count}")
    width = max(len(t) for t in info.topics) if info.topics else 0
    for topic, t in sorted(info.topics.items()):
        qos = "" if t.qos is None else f"  {t.qos.reliability.name.lower()}, {t.qos.durability.name.lower()}"
        print(f"  {topic:<{width}}  {t.count:>6}  {t.msgtype}{qos}")
    return 0


def _play(args) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from partmotion_ros.tools.bag.player import play

    bag_info(args.bag)  # a bad bag fails before ROS starts
    rclpy.init()
    node = rclpy.create_node("partmotion_bag_player")
    try:
        n = play(args.bag, node, rate=args.rate, topics=args.topics, wait_for_subscribers_s=args.wait)
        print(f"published {n} messages from {args.bag}")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _eval(args) -> int:
    from partmotion_core.predictor import load_predictor
    from partmotion_ros.tools.bag.replay import evaluate_bag, format_bag_report

    predictors = {
        "hybrid": load_predictor("hybrid", args.model),
        "model": load_predictor("model", args.model),
    }
    if not args.no_baseline:
        predictors["screw-fit"] = load_predictor("screw-fit")
    reports = [
        evaluate_bag(
            b,
            predictors,
            sync_tolerance=args.sync_tolerance,
            min_pose_delta=args.min_pose_delta,
            with_emd=not args.no_emd,
        )
        for b in args.bag
    ]
    for r in reports:
        print(format_bag_report(r) + "\n")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(reports if len(reports) > 1 else reports[0], indent=2))
    return 0


def _record_parser(sub) -> None:
    """record-synthetic's arguments."""
    r = sub.add_parser("record-synthetic", help="simulate a robot watching an object open; write an MCAP bag")
    r.add_argument("--out", required=True, type=Path)
    r.add_argument("--category", required=True, choices=ALL_CATEGORIES)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument(
        "--joints",
        type=int,
        default=None,
        help="take the first instance from --seed on with this many joints",
    )
    r.add_argument("--frames", type=int, default=8)
    r.add_argument("--rate", dest="rate_hz", type=float, default=5.0, help="clouds per second")
    r.add_argument(
        "--joint-rate",
        dest="joint_rate_hz",
        type=float,
        default=None,
        help="joint states per second (default: one per cloud)",
    )
    r.add_argument("--points", type=int, default=2048)
    r.add_argument("--partial", action="store_true", help="single-view clouds from one camera")
    r.add_argument(
        "--noise", type=float, default=0.0, help="Gaussian sigma as a fraction of the object extent"
    )
    r.add_argument("--outliers", type=float, default=0.0, help="fraction of outlier points")
    r.add_argument(
        "--open-joint",
        type=int,
        default=None,
        help="open only this movable joint (the others stay closed) and publish its state alone",
    )
    r.add_argument(
        "--publish-all",
        action="store_true",
        help="with --open-joint, publish every joint's state (the closed ones held at their limits)",
    )
    camera_motion_argument(
        r, "the sensor moves by METRES and turns by DEGREES from the first frame to the last"
    )
    r.add_argument("--overwrite", action="store_true")
    r.set_defaults(run=_record)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="partmotion-bag", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    _record_parser(sub)
    i = sub.add_parser("info", help="topics, message counts, duration")
    i.add_argument("bag", type=Path)
    i.set_defaults(run=_info)
    pl = sub.add_parser("play", help="publish a bag into the live ROS graph with its timing")
    pl.add_argument("bag", type=Path)
    pl.add_argument("--rate", type=float, default=1.0)
    pl.add_argument("--topics", nargs="+", default=None)
    pl.add_argument("--wait", type=float, default=2.0, help="seconds to wait for subscribers before playing")
    pl.set_defaults(run=_play)
    e = sub.add_parser(
        "eval", help="pair frames as the node does, predict, score against the bag's ground truth"
    )
    e.add_argument("bag", type=Path, nargs="+")
    e.add_argument("--model", type=Path, default=None, help="checkpoint (default: the shipped model)")
    e.add_argument("--sync-tolerance", type=float, default=SYNC_TOLERANCE, help="as the node's parameter")
    e.add_argument("--min-pose-delta", type=float, default=MIN_POSE_DELTA, help="as the node's parameter")
    e.add_argument("--no-baseline", action="store_true", help="skip the classical screw-fit baseline")
    e.add_argument("--no-emd", action="store_true")
    e.add_argument("--out", type=Path, default=None)
    e.set_defaults(run=_eval)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.run(args)
    except (BagError, ValueError, FileNotFoundError) as e:
        print(f"partmotion-bag: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
