"""Every method on the same samples of a dataset: the methods as functions of (data, sample),
the metrics of each sample gathered per category, overall, per object and per joint
(report.py prints them)."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

from partmotion_core.fit.joints import MIN_PART_POINTS, PRISMATIC, REVOLUTE, EstimatedJoint, JointMotion
from partmotion_core.fit.registration import CameraMotion
from partmotion_core.metrics import ARTICULATION_METRICS, emd, joint_metrics, mean_over_joints, sample_metrics
from partmotion_core.report import METRICS, camera_summary, summary
from partmotion_core.rigid import move, rotation_angle_deg

MAX_OBJECT_ROWS = 24  # a per-object table for sets of at most this many objects (the real ones)


class Answer(NamedTuple):
    """A method's answer on one sample: I1 predicted at φ3, the joints it found and the camera
    motion it found (None where the method gives none)."""

    points: np.ndarray
    joints: list[EstimatedJoint] | None = None
    camera: CameraMotion | None = None


# (data, sample index) -> its Answer; a method that refuses the sample (more joints than it takes,
# say) raises ValueError and is counted
EvalMethod = Callable[[dict[str, np.ndarray], int], Answer]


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
    _, first = np.unique(data["category"], return_index=True)
    return sorted(first.tolist())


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


def identity_method(data, i) -> Answer:
    return Answer(data["points1"][i])


def told_pose_floor(data, i) -> Answer:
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
    return Answer(out)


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


def predictor_method(predictor, types_given: bool = True) -> EvalMethod:
    """Any method of load_predictor on the sample's two frames, through its encode/predict calls."""

    def predict(data, i) -> Answer:
        state = encode_sample(predictor, data, i, types_given)
        (points,) = predictor.predict(state, data["pose3"][i][None, : state.n_joints])
        return Answer(points, predictor.articulation(state), state.camera)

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


def camera_moved(data: dict[str, np.ndarray], i: int) -> bool:
    """Whether sample i's camera moved between its frames (a dataset from before says still)."""
    return "camera_motion" in data and _moved(data["camera_motion"][i])


# the sample's arrays sample_metrics reads
SAMPLE_KEYS = (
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


def sample_row(data: dict[str, np.ndarray], i: int, method: EvalMethod, with_emd: bool) -> tuple[dict, dict]:
    """One method's metrics on sample i ({"refused": 1} where it refuses) and its joints' metrics
    by joint index."""
    try:
        pred, joints, camera = method(data, i)
    except ValueError:
        return {"refused": 1.0}, {}
    args = {k: data[k][i] for k in SAMPLE_KEYS if k in data}
    row = sample_metrics(pred=pred, with_emd=with_emd, **args)
    if camera is not None and "camera_motion" in data:
        row |= camera_metrics(camera, data["camera_motion"][i].astype(float), float(data["scale"][i]))
    found = {}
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
    return row, found


def summarise(rows: dict[str, list[dict]], selected: np.ndarray, floor: list[float] | None) -> dict:
    """Every method's metrics over the selected samples, its refusals, its moving-part error over
    the identity's on the samples it answered, and the EMD floor where measured."""
    out = {}
    ident = [r.get("epe_moving", np.nan) for r, s in zip(rows.get("identity", []), selected) if s]
    for name, method_rows in rows.items():
        vals = [r for r, s in zip(method_rows, selected) if s]
        out[name] = {m: summary(m, [v.get(m, np.nan) for v in vals]) for m in METRICS}
        out[name]["refused"] = int(sum(v.get("refused", 0) for v in vals))
        if ident:
            own = np.array([v.get("epe_moving", np.nan) for v in vals])
            ok = ~np.isnan(own) & ~np.isnan(ident)
            out[name]["ratio"] = float(own[ok].mean() / np.mean(np.asarray(ident)[ok])) if ok.any() else None
    if floor is not None:
        out["emd_floor"] = float(np.mean([f for f, s in zip(floor, selected) if s]) * 100)
    out["samples"] = int(np.sum(selected))
    return out


def _per_joint(joints: dict[int, list[dict]]) -> dict[str, dict]:
    """Per joint index over every sample that moves it: axis/slide and pivot medians, IoU and
    type-right means, and the IoU's median (several joints moving: which joint a method gets
    wrong, and how its typical part is)."""
    return {
        str(k): {m: summary(m, [v.get(m, np.nan) for v in vals]) for m in ARTICULATION_METRICS}
        | {"iou_median": summary("iou", [v.get("iou", np.nan) for v in vals], median=True)}
        | {"samples": len(vals)}
        for k, vals in sorted(joints.items())
    }


def evaluate(
    data: dict[str, np.ndarray], methods: dict[str, EvalMethod], with_emd: bool = True, progress: bool = True
) -> dict:
    """Per-category, overall, per-object (sets of at most MAX_OBJECT_ROWS objects: the real ones,
    where a rule is judged object by object), per-joint and camera summaries of every method's
    metrics, plus the EMD floor."""
    n = len(data["points1"])
    rows: dict[str, list[dict]] = {m: [] for m in methods}
    per_joint: dict[str, dict[int, list[dict]]] = {m: {} for m in methods}
    floor = [] if with_emd else None
    for i in tqdm(range(n), desc="evaluate", disable=not progress):
        for name, method in methods.items():
            row, found = sample_row(data, i, method, with_emd)
            rows[name].append(row)
            for k, m in found.items():
                per_joint[name].setdefault(k, []).append(m)
        if floor is not None:
            floor.append(emd(data["target1"][i], data["points3"][i]))
    categories, objects = data["category"], data["object_id"]
    names = np.unique(objects)
    return {
        "per_category": {str(c): summarise(rows, categories == c, floor) for c in np.unique(categories)},
        "overall": summarise(rows, np.ones(n, dtype=bool), floor),
        "per_object": {
            str(o): summarise(rows, objects == o, floor) | {"iou_median": _iou_medians(rows, objects == o)}
            for o in (names if len(names) <= MAX_OBJECT_ROWS else [])
        },
        "camera": {
            name: camera_summary(rs) for name, rs in rows.items() if any("still_right" in r for r in rs)
        },
        "per_joint": {name: _per_joint(joints) for name, joints in per_joint.items() if joints},
    }


def _iou_medians(rows: dict[str, list[dict]], selected: np.ndarray) -> dict[str, float | None]:
    """Per method the median over the selected samples of each sample's mean part IoU."""
    return {
        name: summary("iou", [r.get("iou", np.nan) for r, s in zip(rs, selected) if s], median=True)
        for name, rs in rows.items()
    }
