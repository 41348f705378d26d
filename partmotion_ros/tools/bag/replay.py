"""Offline replay of a bag: frames paired exactly as the node pairs them, predictions scored
against the bag's ground truth (see partmotion_ros.tools.bag.record for the topics). No DDS involved."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from sensor_msgs.msg import PointCloud2

from partmotion_core.fit.joints import MIN_PART_POINTS, EstimatedJoint
from partmotion_core.metrics import (
    ARTICULATION_METRICS,
    POINT_METRICS,
    articulation_metrics,
    emd,
    sample_metrics,
)
from partmotion_core.predictor import Method
from partmotion_core.report import summary
from partmotion_core.rigid import canonical_frame
from partmotion_ros.intake import MAX_EXTRAPOLATION, MIN_POSE_DELTA, SYNC_TOLERANCE, CloudDropped, FrameIntake
from partmotion_ros.pairing import Frame, check_queries, moved_joints
from partmotion_ros.pointcloud2 import CloudFormatError, read_field, read_xyz
from partmotion_ros.tools.bag.mcap import BagError, bag_info, read_bag
from partmotion_ros.tools.bag.record import (
    CLOUD_TOPIC,
    GT_CLOUDS,
    GT_DESCRIPTION,
    GT_POSES,
    GT_TARGETS,
    JOINT_TOPIC,
)


@dataclass
class GroundTruth:
    description: dict
    poses: np.ndarray  # (K, J) query poses, joint units
    clouds: list[np.ndarray]  # K independent samples of the object at the query poses
    targets: np.ndarray  # (K, N, 3) the reference frame's points at the query poses
    labels: np.ndarray  # (N,) joint index moving each reference point, -1 static, -2 outlier


@dataclass
class ReplayResult:
    pair: tuple[Frame, Frame] | None
    joint_names: list[str]
    counts: dict[str, int]
    problems: list[str]  # one line per dropped cloud or ignored joint state


def replay_pairs(
    path: str | Path,
    cloud_topic: str = CLOUD_TOPIC,
    joint_topic: str = JOINT_TOPIC,
    sync_tolerance: float = SYNC_TOLERANCE,
    min_pose_delta: float = MIN_POSE_DELTA,
    joint_names: list[str] | None = None,
) -> ReplayResult:
    """Feed the bag's clouds and joint states, in recorded order, through the node's FrameIntake."""
    topics = bag_info(path).topics
    for topic, kind in (
        (cloud_topic, "sensor_msgs/msg/PointCloud2"),
        (joint_topic, "sensor_msgs/msg/JointState"),
    ):
        if topic not in topics:
            raise BagError(f"bag {path} has no topic {topic}; its topics are {', '.join(sorted(topics))}")
        if topics[topic].msgtype != kind:
            raise BagError(f"topic {topic} in bag {path} holds {topics[topic].msgtype}, not {kind}")
    intake = FrameIntake(sync_tolerance, min_pose_delta, joint_names)
    problems: list[str] = []
    for m in read_bag(path, [cloud_topic, joint_topic]):
        try:
            if m.topic == joint_topic:
                intake.joint_state(m.msg)
            else:
                intake.cloud(m.msg)
        except (CloudDropped, ValueError) as e:
            problems.append(f"{m.topic} at {m.stamp_ns / 1e9:.3f} s: {e}")
    intake.flush()
    return ReplayResult(intake.pair, list(intake.pairer.joint_names or []), dict(intake.counts), problems)


def _points(msg: PointCloud2, what: str) -> np.ndarray:
    try:
        return read_xyz(msg).points.astype(np.float64)
    except CloudFormatError as e:
        raise BagError(f"{what}: {e}") from None


def read_ground_truth(path: str | Path) -> GroundTruth:
    """The ground-truth topics of a bag written by `partmotion-bag record-synthetic`."""
    topics = bag_info(path).topics
    missing = [t for t in (GT_DESCRIPTION, GT_POSES, GT_CLOUDS, GT_TARGETS) if t not in topics]
    if missing:
        raise BagError(
            f"bag {path} has no ground truth (missing {', '.join(missing)}); "
            "only bags from `partmotion-bag record-synthetic` can be scored"
        )
    description, poses, clouds, targets, labels = None, [], [], [], None
    for m in read_bag(path, [GT_DESCRIPTION, GT_POSES, GT_CLOUDS, GT_TARGETS]):
        if m.topic == GT_DESCRIPTION:
            description = json.loads(m.msg.data)
        elif m.topic == GT_POSES:
            poses.append(np.asarray(m.msg.position, dtype=np.float64))
        elif m.topic == GT_CLOUDS:
            clouds.append(_points(m.msg, GT_CLOUDS))
        else:
            targets.append(_points(m.msg, GT_TARGETS))
            labels = read_field(m.msg, "label").astype(np.int64).reshape(-1)
    if description is None or not poses or len({len(poses), len(clouds), len(targets)}) != 1:
        raise BagError(
            f"bag {path} has incomplete ground truth ({len(poses)} poses, {len(clouds)} clouds, "
            f"{len(targets)} targets)"
        )
    return GroundTruth(description, np.stack(poses), clouds, np.stack(targets), labels)


def evaluate_bag(
    path: str | Path,
    predictors: Mapping[str, Method],
    sync_tolerance: float = SYNC_TOLERANCE,
    min_pose_delta: float = MIN_POSE_DELTA,
    with_emd: bool = True,
) -> dict:
    """Pair the bag's frames as the node does, predict the query poses with each of `predictors`
    (name -> any load_predictor method), score against the truth beside the identity.

    Metrics ×100 in the canonical frame of the pair (centred, largest extent 1), as partmotion-eval
    reports them; PAE in degrees."""
    gt = read_ground_truth(path)
    d = gt.description
    replay = _replayed_pair(path, gt, sync_tolerance, min_pose_delta)
    first, second = replay.pair
    prismatic = np.array([t == "prismatic" for t in d["joint_types"]])
    # as the node does: joints that held still are left out of the encoding, and must stay still
    moved = moved_joints(first, second, min_pose_delta)
    extrapolated, refusal = check_queries(
        gt.poses, first, second, moved, min_pose_delta, d["joint_names"], MAX_EXTRAPOLATION
    )
    if refusal is not None:
        raise BagError(f"bag {path}: the node would refuse its ground-truth queries: {refusal}")
    center, scale = canonical_frame(first.points, second.points)  # the Predictor's frame

    def canon(x):
        return (x - center) / scale

    preds, joints = _predicted(predictors, gt, first, second, moved, canon)
    preds["identity"] = np.repeat(first.points[None], len(gt.poses), axis=0)
    rows, floors = _scored_queries(gt, first, preds, canon, np.where(prismatic, scale, 1.0), with_emd)

    return {
        "bag": str(path),
        "category": d["category"],
        "joint_names": d["joint_names"],
        "pair": {
            "first_stamp_ns": first.stamp_ns,
            "second_stamp_ns": second.stamp_ns,
            "first_pose": first.pose.tolist(),
            "second_pose": second.pose.tolist(),
        },
        "held_joints": [n for n, m in zip(d["joint_names"], moved) if not m],
        "counts": replay.counts,
        "problems": replay.problems,
        "queries": gt.poses.tolist(),
        "extrapolated": extrapolated.tolist(),
        "methods": {name: {m: _mean(rows[name], m) for m in POINT_METRICS} for name in preds},
        # of the joints each method found; pivot distance ×100 of the extent, angles in degrees
        "joints": {name: {m: summary(m, [v]) for m, v in j.items()} for name, j in joints.items()},
        "per_query": {
            name: [{m: (v * (1 if m == "pae" else 100)) for m, v in r.items()} for r in rows[name]]
            for name in preds
        },
        "emd_floor": float(np.mean(floors) * 100) if floors else None,
    }


def _replayed_pair(path: str | Path, gt, sync_tolerance: float, min_pose_delta: float):
    """The bag replayed as the node pairs it; BagError when it yields no pair, or not the pair
    whose reference frame the ground truth describes."""
    d = gt.description
    replay = replay_pairs(
        path, sync_tolerance=sync_tolerance, min_pose_delta=min_pose_delta, joint_names=d["joint_names"]
    )
    if replay.pair is None:
        raise BagError(
            f"bag {path} never yields a frame pair ({replay.counts['clouds']} clouds, "
            f"{replay.counts['dropped_unsynced']} without a joint state within {sync_tolerance} s, "
            f"{replay.counts['dropped_bad']} unusable"
            + (f"; first problem: {replay.problems[0]}" if replay.problems else "")
            + ")"
        )
    first, _ = replay.pair
    if first.stamp_ns != d["reference_stamp_ns"] or len(first.points) != gt.targets.shape[1]:
        raise BagError(
            f"the pairing's reference frame (stamp {first.stamp_ns}) is not the frame the ground truth "
            f"describes (stamp {d['reference_stamp_ns']}); was the first cloud dropped?"
        )
    return replay


def _mean(rows: list[dict], metric: str) -> float | None:
    """A metric's mean over the queries, ×100 (PAE in degrees as it is); None if never finite."""
    vals = np.array([r.get(metric, np.nan) for r in rows], dtype=float)
    return None if not np.isfinite(vals).any() else float(np.nanmean(vals) * (1 if metric == "pae" else 100))


def _predicted(predictors: Mapping[str, Method], gt, first, second, moved: np.ndarray, canon):
    """Per method, its prediction at the ground-truth queries and the metrics of its joints."""
    d = gt.description
    prismatic = np.array([t == "prismatic" for t in d["joint_types"]])
    a, b, queries = first.pose[moved], second.pose[moved], gt.poses[:, moved]
    preds, joints = {}, {}
    for name, p in predictors.items():
        state = p.encode(first.points, a, second.points, b, prismatic=prismatic[moved])
        preds[name] = p.predict(state, queries)
        found = _in_bag_joints(p.articulation(state), np.flatnonzero(moved))
        joints[name] = articulation_metrics(
            [replace(jm, pivot=canon(jm.pivot)) for jm in found],
            gt.labels,
            prismatic,
            np.asarray(d["joint_axes"], dtype=np.float64),
            canon(np.asarray(d["joint_points"], dtype=np.float64)),
            moved,
            MIN_PART_POINTS,
        )
    return preds, joints


def _scored_queries(gt, first, preds: dict, canon, unit: np.ndarray, with_emd: bool):
    """Per method, the metrics of its prediction at each ground-truth query; the EMD floors."""
    d = gt.description
    prismatic = np.array([t == "prismatic" for t in d["joint_types"]])
    axes = np.asarray(d["joint_axes"], dtype=np.float64)
    true_ref = np.asarray(d["reference_pose"], dtype=np.float64)
    rows: dict[str, list[dict]] = {name: [] for name in preds}
    floors = []
    for k, q in enumerate(gt.poses):
        args = dict(
            points1=canon(first.points),
            points3=canon(gt.clouds[k]),
            target1=canon(gt.targets[k]),
            labels1=gt.labels,
            joint_type=prismatic.astype(int),
            joint_axis=axes,
            pose1=true_ref / unit,
            pose3=q / unit,
            joint_mask=np.ones(len(q), bool),
            with_emd=with_emd,
        )
        for name, p in preds.items():
            rows[name].append(sample_metrics(pred=canon(p[k]), **args))
        if with_emd:
            floors.append(emd(args["target1"], args["points3"]))
    return rows, floors


def _in_bag_joints(found: list[EstimatedJoint], moved_index: np.ndarray) -> list[EstimatedJoint]:
    """Joints found on the moved joints alone, renumbered as the bag's joints (labels too)."""
    if not found:
        return []
    relabel = np.concatenate([[0], moved_index + 1])
    labels = relabel[found[0].labels]
    return [replace(jm, joint=int(moved_index[jm.joint]), labels=labels) for jm in found]


def format_bag_report(report: dict) -> str:
    floor = report["emd_floor"]
    pair = report["pair"]
    lines = [
        f"{report['bag']} ({report['category']}, joints {', '.join(report['joint_names'])})",
        f"pair: {np.round(pair['first_pose'], 3).tolist()} -> {np.round(pair['second_pose'], 3).tolist()}, "
        f"{len(report['queries'])} queries ({sum(report['extrapolated'])} extrapolated)"
        + (f"; EMD floor {floor:.2f}" if floor is not None else "")
        + (f"; held (did not move): {', '.join(report['held_joints'])}" if report.get("held_joints") else ""),
        "| method | EMD | CD | EPE | EPE moving | ×identity | PAE ° | PTE |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    ident = report["methods"]["identity"]["epe_moving"]
    for name, m in report["methods"].items():
        cell = lambda k: "-" if m.get(k) is None else f"{m[k]:.2f}"
        ratio = "-" if not ident or m["epe_moving"] is None else f"{m['epe_moving'] / ident:.2f}"
        lines.append(
            f"| {name} | {cell('emd')} | {cell('cd')} | {cell('epe')} | {cell('epe_moving')} | {ratio} | "
            f"{cell('pae')} | {cell('pte')} |"
        )
    lines += [
        "",
        "| joints found | axis ° | pivot | slide ° | IoU | type right |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, j in report["joints"].items():
        lines.append(
            f"| {name} | "
            + " | ".join("-" if j[k] is None else f"{j[k]:.2f}" for k in ARTICULATION_METRICS)
            + " |"
        )
    return "\n".join(lines)
