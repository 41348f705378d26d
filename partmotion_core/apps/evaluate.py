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
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from partmotion_core.data.dataset import load_split, read_manifest
from partmotion_core.data.render import prediction_sheet
from partmotion_core.fit.geometry import move
from partmotion_core.fit.joints import MIN_PART_POINTS, PRISMATIC, REVOLUTE, EstimatedJoint, JointMotion
from partmotion_core.fit.refine import RefineConfig
from partmotion_core.fit.registration import CAMERA_MODES, CameraConfig, CameraMotion
from partmotion_core.metrics import (
    ARTICULATION_METRICS,
    POINT_METRICS,
    emd,
    joint_metrics,
    mean_over_joints,
    rotation_angle_deg,
    sample_metrics,
)
from partmotion_core.predictor import METHODS, load_predictor

METRICS = POINT_METRICS + ARTICULATION_METRICS
COLUMNS = ("emd", "cd", "epe", "epe_moving", "ratio", "epe_static", "epe_clutter", "pae", "pte")
COLUMNS += ARTICULATION_METRICS
HEADERS = dict(
    zip(COLUMNS, ("EMD", "CD", "EPE", "EPE moving", "×identity", "EPE static", "EPE clutter", "PAE °", "PTE"))
) | {"axis": "axis °", "pivot": "pivot", "slide": "slide °", "iou": "IoU", "type": "type right"}
UNSCALED = ("pae", "axis", "slide", "iou", "type")  # degrees and ratios; the rest are lengths, reported ×100
MEDIANS = ("axis", "pivot", "slide")  # a few joints found on the wrong edge must not hide the typical one
MAX_OBJECT_ROWS = 24  # a per-object table for sets of at most this many objects (the real ones)
# (data, sample index) -> (predicted I1 at φ3, the joints the method found or None, the camera
# motion it found or None); a method that refuses the sample (more joints than it takes, say)
# raises ValueError and is counted
Method = Callable[
    [dict[str, np.ndarray], int], tuple[np.ndarray, list[EstimatedJoint] | None, CameraMotion | None]
]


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


def moving_joints(data: dict[str, np.ndarray]) -> np.ndarray:
    """(N, J): which joints of each sample moved between its two frames."""
    return data["joint_mask"] & (data["pose2"] != data["pose1"])


def most_joints_per_category(data: dict[str, np.ndarray]) -> list[int]:
    """Per category the first sample with the most joints moving, where two or more move."""
    moving = moving_joints(data).sum(1)
    rows = []
    for c in np.unique(data["category"]):
        idx = np.flatnonzero(data["category"] == c)
        best = idx[np.argmax(moving[idx])]
        if moving[best] >= 2:
            rows.append(int(best))
    return sorted(rows)


def identity_method(data, i) -> tuple[np.ndarray, None, None]:
    return data["points1"][i], None, None


def told_pose_floor(data, i) -> tuple[np.ndarray, None, None]:
    """The true motion to φ3 from the told φ1, less the share of its error the frames show: what a
    perfect fit told noisy poses still gets wrong. Of the readings' errors e1, e2 the frames show
    e2 - e1 (they show the true Δφ), never (e1 + e2) / 2, by which each part stays off at φ3."""
    x3, labels = data["target1"][i].astype(float), data["labels1"][i]
    out = x3.copy()
    for j in np.flatnonzero(data["joint_mask"][i]):
        part = labels == j
        off = (data["told1"][i][j] - data["pose1"][i][j] + data["told2"][i][j] - data["pose2"][i][j]) / 2
        true = JointMotion(
            int(j),
            PRISMATIC if data["joint_type"][i][j] else REVOLUTE,
            data["joint_axis"][i][j].astype(float),
            data["joint_point"][i][j].astype(float),
            scale=float(data["joint_rate"][i][j]),
        )
        out[part] = move(x3[part], true.transform(off))
    return out, None, None


def encode_sample(predictor, data: dict[str, np.ndarray], i: int, types_given: bool = True):
    """Any method of load_predictor's encode of sample i's two frames (its joints, seed i), told
    the poses `told1`, `told2` where the data has them (with_told_poses), else the true ones, the
    joints' types unless not types_given (the fits then find them), and each frame's sensor
    position where the data has one (single views)."""
    j = int(data["joint_mask"][i].sum())
    return predictor.encode(
        data["points1"][i],
        data.get("told1", data["pose1"])[i][:j],
        data["points2"][i],
        data.get("told2", data["pose2"])[i][:j],
        prismatic=(data["joint_type"][i][:j] == 1) if types_given else [None] * j,
        seed=i,
        viewpoint1=_viewpoint(data, "viewpoint1", i),
        viewpoint2=_viewpoint(data, "viewpoint2", i),
    )


def _viewpoint(data: dict[str, np.ndarray], key: str, i: int) -> np.ndarray | None:
    """Sample i's sensor position for a frame where the data has one (single views), else None."""
    v = data.get(key)
    return None if v is None or not np.isfinite(v[i]).all() else v[i].astype(float)


def with_told_poses(data: dict[str, np.ndarray], sigma: float, seed: int = 0) -> dict[str, np.ndarray]:
    """The samples with the poses a method is told beside the true ones: φ1 and φ2 of each
    joint that moved, plus Gaussian noise of sigma (radians, or metres: scaled like the points),
    as a robot reads them off a gripper or a tracker. A joint that held still stays held (the
    node holds what moved less than min_pose_delta); the metrics keep the true poses."""
    rng = np.random.default_rng(seed)
    unit = np.where(data["joint_type"] == 1, data["scale"][:, None], 1.0)
    moved = data["pose1"] != data["pose2"]
    told = {}
    for k in ("pose1", "pose2"):
        noise = rng.normal(0.0, sigma, data[k].shape) / unit
        told[k] = (data[k] + np.where(moved, noise, 0.0)).astype(data[k].dtype)
    return {**data, "told1": told["pose1"], "told2": told["pose2"]}


def predictor_method(predictor, types_given: bool = True) -> Method:
    """Any method of load_predictor on the sample's two frames, through its encode/predict calls."""

    def predict(data, i):
        state = encode_sample(predictor, data, i, types_given)
        pose3 = data["pose3"][i][None, : state.n_joints]
        return predictor.predict(state, pose3)[0], predictor.articulation(state), state.camera

    return predict


def camera_metrics(camera: CameraMotion, truth: np.ndarray, scale: float) -> dict[str, float]:
    """A found camera motion against the true one (4, 4, canonical units): whether it says
    still exactly where the camera was, and where it moved, the rotation's error (degrees) and
    the translation's at the object's centre (mm)."""
    moved = _moved(truth)
    out = {"still_right": float(camera.moved == moved)}
    if moved:
        out["camera_deg"] = rotation_angle_deg(camera.rotation, truth[:3, :3])
        out["camera_mm"] = float(np.linalg.norm(camera.translation - truth[:3, 3]) * scale * 1000)
    return out


def _moved(truth: np.ndarray) -> bool:
    """Whether a true camera motion (4, 4) moved the camera."""
    return bool(np.abs(truth - np.eye(4)).max() > 1e-6)


def _camera_moved(data: dict[str, np.ndarray], i: int) -> bool:
    """Whether sample i's camera moved between its frames (a dataset from before says still)."""
    return "camera_motion" in data and _moved(data["camera_motion"][i])


def _camera_summary(rows: list[dict]) -> dict[str, float | None]:
    """The camera metrics over samples: medians and 90th percentiles of the errors (moved
    cameras), the share of samples whose stillness was called right."""
    out: dict[str, float | None] = {}
    for k in ("camera_deg", "camera_mm"):
        v = np.array([r[k] for r in rows if k in r])
        out[f"{k}_median"] = float(np.median(v)) if len(v) else None
        out[f"{k}_p90"] = float(np.percentile(v, 90)) if len(v) else None
    right = [r["still_right"] for r in rows if "still_right" in r]
    out["still_right"] = float(np.mean(right)) if right else None
    out["moved"] = int(sum("camera_deg" in r for r in rows))
    return out


def summary(metric: str, values, median: bool = False) -> float | None:
    """A metric over samples as reported: the mean (the median for MEDIANS, or asked), ×100
    unless UNSCALED; None where no sample has it."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    if not len(v):
        return None
    middle = np.median(v) if median or metric in MEDIANS else v.mean()
    return float(middle * (1 if metric in UNSCALED else 100))


def evaluate(
    data: dict[str, np.ndarray], methods: dict[str, Method], with_emd: bool = True, progress: bool = True
) -> dict:
    """Per-category and overall means (×100) of every metric for every method, plus the floor."""
    n = len(data["points1"])
    rows: dict[str, list[dict]] = {m: [] for m in methods}
    per_joint: dict[str, dict[int, list[dict]]] = {m: {} for m in methods}
    floor = []
    for i in tqdm(range(n), desc="evaluate", disable=not progress):
        keys = (
            "points1",
            "points3",
            "target1",
            "labels1",
            "joint_type",
            "joint_axis",
            "pose1",
            "pose3",
            "joint_mask",
            "joint_rate",
            "clutter1",
        )
        args = {k: data[k][i] for k in keys if k in data}
        for name, method in methods.items():
            try:
                pred, joints, camera = method(data, i)
            except ValueError:
                rows[name].append({"refused": 1.0})
                continue
            row = sample_metrics(pred=pred, with_emd=with_emd, **args)
            if camera is not None and "camera_motion" in data:
                row |= camera_metrics(camera, data["camera_motion"][i].astype(float), float(data["scale"][i]))
            if joints is not None:
                found = joint_metrics(
                    joints,
                    args["labels1"],
                    args["joint_type"],
                    args["joint_axis"],
                    data["joint_point"][i],
                    args["joint_mask"],
                    MIN_PART_POINTS,
                )
                row |= mean_over_joints(found)
                for k, m in found.items():
                    per_joint[name].setdefault(k, []).append(m)
            rows[name].append(row)
        if with_emd:
            floor.append(emd(args["target1"], args["points3"]))
    categories = data["category"]

    def summarise(select_rows):
        out = {}
        ident = [r.get("epe_moving", np.nan) for r, s in zip(rows.get("identity", []), select_rows) if s]
        for name in methods:
            vals = [r for r, s in zip(rows[name], select_rows) if s]
            out[name] = {m: summary(m, [v.get(m, np.nan) for v in vals]) for m in METRICS}
            out[name]["refused"] = int(sum(v.get("refused", 0) for v in vals))
            if ident:  # the moving-part error over the identity's, on the samples the method answered
                own = np.array([v.get("epe_moving", np.nan) for v in vals])
                ok = ~np.isnan(own) & ~np.isnan(ident)
                out[name]["ratio"] = (
                    float(own[ok].mean() / np.mean(np.asarray(ident)[ok])) if ok.any() else None
                )
        if with_emd:
            out["emd_floor"] = float(np.mean([f for f, s in zip(floor, select_rows) if s]) * 100)
        out["samples"] = int(np.sum(select_rows))
        return out

    objects = data["object_id"]
    names = np.unique(objects)
    report = {
        "per_category": {str(c): summarise(categories == c) for c in np.unique(categories)},
        "overall": summarise(np.ones(n, dtype=bool)),
        # per object where the set holds few (the real objects: a rule is judged object by object)
        "per_object": {
            str(o): summarise(objects == o) | {"iou_median": _iou_medians(rows, objects == o)}
            for o in (names if len(names) <= MAX_OBJECT_ROWS else [])
        },
        # the camera motion found against the true one, per method that finds one
        "camera": {
            name: _camera_summary(rs) for name, rs in rows.items() if any("still_right" in r for r in rs)
        },
        # per joint index over every sample that moves it: axis/slide and pivot medians, IoU and
        # type-right means, and the IoU's median (several joints moving: which joint each method
        # gets wrong, and how its typical part is)
        "per_joint": {
            name: {
                str(k): {m: summary(m, [v.get(m, np.nan) for v in vals]) for m in ARTICULATION_METRICS}
                | {"iou_median": summary("iou", [v.get("iou", np.nan) for v in vals], median=True)}
                | {"samples": len(vals)}
                for k, vals in sorted(joints.items())
            }
            for name, joints in per_joint.items()
            if joints
        },
    }
    return report


def _iou_medians(rows: dict[str, list[dict]], selected: np.ndarray) -> dict[str, float | None]:
    """Per method the median over the selected samples of each sample's mean part IoU."""
    return {
        name: summary("iou", [r.get("iou", np.nan) for r, s in zip(rs, selected) if s], median=True)
        for name, rs in rows.items()
    }


def _cells(m: dict, keys) -> str:
    """A table row's cells: each metric to two decimals, '-' where a method has none."""
    return " | ".join("-" if m.get(k) is None else f"{m[k]:.2f}" for k in keys)


def format_report(report: dict) -> str:
    lines = []
    for group, r in list(report["per_category"].items()) + [("overall", report["overall"])]:
        floor = r.get("emd_floor")
        lines.append(
            f"\n### {group} ({r['samples']} samples"
            + (f", EMD floor {floor:.2f})" if floor is not None else ")")
        )
        lines.append("| method | " + " | ".join(HEADERS[k] for k in COLUMNS) + " | refused |")
        lines.append("| --- " * (len(COLUMNS) + 2) + "|")
        for name, m in r.items():
            if isinstance(m, dict):
                lines.append(f"| {name} | {_cells(m, COLUMNS)} | {m.get('refused', 0)} |")
    if report.get("per_object"):
        lines += _object_table(report["per_object"])
    if report.get("camera"):
        keys = (
            "moved",
            "still_right",
            "camera_deg_median",
            "camera_deg_p90",
            "camera_mm_median",
            "camera_mm_p90",
        )
        lines += [
            "\n### camera motion (errors over the moved cameras; mm at the object's centre)",
            "| method | moved | still right | rotation ° median | p90 | translation mm median | p90 |",
            "| --- " * 7 + "|",
        ]
        for name, m in report["camera"].items():
            lines.append(f"| {name} | {m['moved']} | {_cells(m, keys[1:])} |")
    if any(len(joints) > 1 for joints in report.get("per_joint", {}).values()):
        lines += [
            "\n### per joint (every sample that moves it)",
            "| method | joint | samples | "
            + " | ".join(HEADERS[k] for k in ARTICULATION_METRICS)
            + " | IoU median |",
            "| --- " * (len(ARTICULATION_METRICS) + 4) + "|",
        ]
        for name, joints in report["per_joint"].items():
            for k, m in joints.items():
                lines.append(
                    f"| {name} | {k} | {m['samples']} | {_cells(m, ARTICULATION_METRICS + ('iou_median',))} |"
                )
    return "\n".join(lines)


def _object_table(per_object: dict[str, dict]) -> list[str]:
    """One row per object: per method its moving-part EPE over the identity's, its median part
    IoU and its share of joints typed right."""
    methods = [k for k, m in next(iter(per_object.values())).items() if isinstance(m, dict)]
    methods = [k for k in methods if k not in ("identity", "iou_median")]
    cols = [f"{k} ×identity | {k} IoU median | {k} type right" for k in methods]
    lines = [
        "\n### per object",
        "| object | samples | " + " | ".join(cols) + " |",
        "| --- " * (2 + 3 * len(methods)) + "|",
    ]
    for obj, r in per_object.items():
        cells = []
        for k in methods:
            m = {"ratio": r[k].get("ratio"), "iou_median": r["iou_median"].get(k), "type": r[k].get("type")}
            cells.append(_cells(m, ("ratio", "iou_median", "type")))
        lines.append(f"| {obj} | {r['samples']} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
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
        "--camera-figure",
        type=Path,
        default=None,
        help="PNG of up to four samples whose camera moved: the frames as seen, registered, and the "
        "first method's prediction",
    )
    p.add_argument(
        "--camera",
        choices=CAMERA_MODES,
        default="auto",
        help="auto: the methods register the static body (the sensor may have moved); still: the "
        "frames are taken as one sensor frame",
    )
    args = p.parse_args(argv)
    try:
        if args.per_category is not None and args.per_category < 1:
            raise ValueError("--per-category must be positive")
        manifest = read_manifest(args.data)
        data = select(load_split(args.data, args.split), args.per_category)
        if not data:
            raise ValueError(f"split '{args.split}' of {args.data} is empty")
        if not 0.0 <= args.pose_noise < 1.0:
            raise ValueError("--pose-noise must lie in 0 to 1 (rad or m)")
        if args.pose_noise:
            data = with_told_poses(data, args.pose_noise)
        units_known = manifest["spec"]["sample"].get("pose_units", "joint") == "joint"
        camera = CameraConfig(args.camera)
        fits = dict(units_known=units_known, pose_sigma=args.pose_sigma, camera=camera)
        typed = not args.types_unknown
        joint_rows = most_joints_per_category(data) if args.joints_figure is not None else []
        if args.joints_figure is not None and not joint_rows:
            raise ValueError("--joints-figure needs a sample with two or more joints moving")
        if args.joints_figure is not None and not {"hybrid", "screw-fit"} & set(args.methods):
            raise ValueError("--joints-figure draws a fit's joints: name hybrid or screw-fit in --methods")
        methods: dict[str, Method] = {}
        if "hybrid" in args.methods:
            methods["hybrid"] = predictor_method(load_predictor("hybrid", args.checkpoint, **fits), typed)
        if "model" in args.methods:
            methods["model"] = predictor_method(load_predictor("model", args.checkpoint, camera=camera))
        if args.refine_steps:
            refine = RefineConfig(steps=args.refine_steps)
            methods["model + refine"] = predictor_method(
                load_predictor("model", args.checkpoint, refine=refine)
            )
        if args.ablation is not None:
            methods["w/o NIR"] = predictor_method(load_predictor("model", args.ablation))
        if "screw-fit" in args.methods:
            methods["screw-fit"] = predictor_method(load_predictor("screw-fit", **fits), typed)
        methods["identity"] = identity_method
        if args.pose_noise:
            methods["told-pose floor"] = told_pose_floor
        report = evaluate(data, methods, with_emd=not args.no_emd)
    except (ValueError, FileNotFoundError) as e:
        print(f"partmotion-eval: error: {e}", file=sys.stderr)
        return 1
    if args.figure is not None:
        rows = first_per_category(data)
        preds = {}
        for name, m in methods.items():
            try:
                preds[name] = np.stack([m(data, i)[0] for i in rows])
            except ValueError:  # a method that refuses a row (too many joints) is left out of the figure
                continue
        prediction_sheet(data, {k: v for k, v in preds.items() if k != "identity"}, args.figure, rows)
    if args.joints_figure is not None:
        from partmotion_core.apps.figures import several_joints_figure

        fit = methods["hybrid"] if "hybrid" in methods else methods["screw-fit"]
        several_joints_figure(fit, data, joint_rows, args.joints_figure)
    if args.camera_figure is not None:
        from partmotion_core.apps.figures import camera_figure

        moved = [i for i in range(len(data["points1"])) if _camera_moved(data, i)][:4]
        if not moved:
            print("partmotion-eval: error: --camera-figure needs samples whose camera moved", file=sys.stderr)
            return 1
        name = args.methods[0]
        first = (
            load_predictor("model", args.checkpoint, camera=camera)
            if name == "model"
            else load_predictor(name, None if name == "screw-fit" else args.checkpoint, **fits)
        )
        camera_figure(first, data, moved, args.camera_figure)
    print(format_report(report))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
