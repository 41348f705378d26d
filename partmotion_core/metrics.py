"""Losses and metrics. Metrics are in the canonical frame (largest extent 1); reports show ×100.

EMD  mean distance under the exact optimal bijection (scipy's linear_sum_assignment)
CD   mean of the two directions' mean nearest-neighbour distances
EPE  mean distance between each predicted point and the true position of the same point of I1
PAE  angle (degrees) between the true rotation of a moving part from φ1 to φ3 and the rotation
     fitted (Kabsch) to the predicted motion of its points; prismatic parts: translation error
The joints a method gives (EstimatedJoint), per true moving joint:
axis   angle (degrees) between the estimated and the true revolute axis; an axis and its negative
       with the opposite rotation are one joint, so it is at most 90°
pivot  distance from the estimated pivot to the true axis line (canonical units; revolute only)
slide  the same angle for a prismatic joint's direction
iou    intersection over union of the estimated and the true moving part of I1
A joint the method does not give scores 90° and IoU 0 (and no pivot distance). A joint whose true
part has fewer than `min_points` points in I1 (a door's latch, a part hidden from the camera) is
not scored: two frames cannot show it (the evaluations pass the fit's own least part size).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from partmotion_core.rigid import kabsch, nearest_distance, rotation_about, rotation_angle_deg


# ---------------------------------------------------------------------------------------------
# metrics (numpy)
# ---------------------------------------------------------------------------------------------
def assignment(cost: np.ndarray) -> np.ndarray:
    """perm such that row i <-> column perm[i] is the cheapest one-to-one matching (square cost)."""
    rows, cols = linear_sum_assignment(cost)
    perm = np.empty(len(rows), dtype=np.int64)
    perm[rows] = cols
    return perm


def emd_assignment(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """perm such that a[i] <-> b[perm[i]] is the optimal bijection (equal sizes)."""
    if len(a) != len(b):
        raise ValueError(f"EMD needs clouds of equal size, got {len(a)} and {len(b)}")
    return assignment(cdist(a, b))


def emd(a: np.ndarray, b: np.ndarray) -> float:
    perm = emd_assignment(a, b)
    return float(np.linalg.norm(a - b[perm], axis=1).mean())


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    ab = nearest_distance(cKDTree(b), a).mean()
    ba = nearest_distance(cKDTree(a), b).mean()
    return float((ab + ba) / 2)


def epe(pred: np.ndarray, target: np.ndarray, mask: np.ndarray | None = None) -> float:
    d = np.linalg.norm(pred - target, axis=1)
    if mask is not None:
        if not mask.any():
            return float("nan")
        d = d[mask]
    return float(d.mean())


def part_pose_error(
    points1: np.ndarray, pred: np.ndarray, prismatic: bool, axis: np.ndarray, delta: float
) -> float:
    """PAE for a revolute part (degrees) or the translation error for a prismatic one (canonical
    units): the predicted motion of the part's points against the true motion by `delta`."""
    r_fit, t_fit = kabsch(points1, pred)
    if prismatic:
        return float(np.linalg.norm((pred - points1).mean(0) - axis * delta))
    return rotation_angle_deg(r_fit, rotation_about(axis, delta))


def sample_metrics(
    points1,
    pred,
    points3,
    target1,
    labels1,
    joint_type,
    joint_axis,
    pose1,
    pose3,
    joint_mask,
    with_emd: bool = True,
    joint_rate=None,
    clutter1=None,
) -> dict[str, float]:
    """All metrics of one prediction (canonical units, not yet ×100); joint_rate: joint motion per
    unit of φ (default 1: φ in radians and canonical lengths); clutter1: the points of I1 on clutter
    around the object (their static ones must not move)."""
    rate = np.ones(len(pose1)) if joint_rate is None else np.asarray(joint_rate)
    moving = labels1 >= 0
    out = {
        "epe": epe(pred, target1),
        "epe_moving": epe(pred, target1, moving),
        # what a robot plans around: the points that did not move should stay where they are
        "epe_static": epe(pred, target1, labels1 == -1),
        "cd": chamfer(pred, points3),
    }
    if clutter1 is not None and np.any(clutter1 & (labels1 == -1)):
        out["epe_clutter"] = epe(pred, target1, clutter1 & (labels1 == -1))
    if with_emd:
        out["emd"] = emd(pred, points3)
    rot, trans = [], []
    for k in np.flatnonzero(joint_mask):
        sel = labels1 == k
        if sel.sum() < 3:
            continue
        err = part_pose_error(
            points1[sel],
            pred[sel],
            bool(joint_type[k]),
            joint_axis[k],
            float((pose3[k] - pose1[k]) * rate[k]),
        )
        (trans if joint_type[k] else rot).append(err)
    out["pae"] = float(np.mean(rot)) if rot else float("nan")
    out["pte"] = float(np.mean(trans)) if trans else float("nan")
    return out


def axis_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between two axes, ignoring their signs (0 to 90°)."""
    c = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(min(1.0, c))))


def line_distance(p: np.ndarray, point: np.ndarray, axis: np.ndarray) -> float:
    """The distance of p from the line through `point` along the unit vector `axis`."""
    d = np.asarray(p, float) - point
    return float(np.linalg.norm(d - (d @ axis) * axis))


def part_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 1.0


POINT_METRICS = (
    "emd",
    "cd",
    "epe",
    "epe_moving",
    "epe_static",
    "epe_clutter",
    "pae",
    "pte",
)  # (sample_metrics)
ARTICULATION_METRICS = ("axis", "pivot", "slide", "iou", "type")  # of the joints found (articulation_metrics)


def joint_metrics(
    joints,
    labels1: np.ndarray,
    joint_type: np.ndarray,
    joint_axis: np.ndarray,
    joint_point: np.ndarray,
    joint_mask: np.ndarray,
    min_points: int,
) -> dict[int, dict[str, float]]:
    """Per moving joint k a method gave (EstimatedJoint: joint, type, axis, pivot, labels; 0 static,
    j + 1 joint j) against the truth (labels1: j moved by joint j, -1 static, -2 outliers, left out):
    axis or slide error (degrees), pivot distance from the true axis line (hinges), part IoU and
    whether the type is right (1 or 0). A joint the method does not give scores the worst (90°,
    IoU 0, type wrong); a joint with fewer than min_points points is not scored. Points in the frame
    of joint_point (canonical: largest extent 1)."""
    given = {jm.joint: jm for jm in joints}
    keep = labels1 != -2  # outliers belong to no part
    out = {}
    for k in np.flatnonzero(joint_mask):
        if np.count_nonzero(labels1 == k) < min_points:
            continue
        jm = given.get(int(k))
        key = "slide" if joint_type[k] else "axis"
        if jm is None:
            out[int(k)] = {key: 90.0, "iou": 0.0, "type": 0.0}
            continue
        m = {
            key: axis_error_deg(jm.axis, joint_axis[k]),
            "iou": part_iou((jm.labels == k + 1)[keep], (labels1 == k)[keep]),
        }
        if not joint_type[k]:
            m["pivot"] = line_distance(jm.pivot, joint_point[k], joint_axis[k])
        m["type"] = float((jm.type == "prismatic") == bool(joint_type[k]))
        out[int(k)] = m
    return out


def mean_over_joints(per_joint: dict[int, dict[str, float]]) -> dict[str, float]:
    """Each of ARTICULATION_METRICS averaged over the joints that have it (joint_metrics' output),
    NaN where none has it."""
    out = {}
    for m in ARTICULATION_METRICS:
        v = [j[m] for j in per_joint.values() if m in j]
        out[m] = float(np.mean(v)) if v else float("nan")
    return out


def articulation_metrics(*args, **kwargs) -> dict[str, float]:
    """joint_metrics (same arguments), each metric the mean over the sample's scored joints."""
    return mean_over_joints(joint_metrics(*args, **kwargs))


# ---------------------------------------------------------------------------------------------
# losses (torch)
# ---------------------------------------------------------------------------------------------
# Distances enter the losses through a Huber function: quadratic below `delta`, linear above.
# A plain distance (L1-like) has unit gradients at any error, so while the network cannot yet tell
# static from moving points, the static majority pins every prediction at the identity (the
# median); the quadratic zone lets it move off the identity first. delta is in canonical units.
HUBER_DELTA = 0.1


def huber(d: torch.Tensor, delta: float = HUBER_DELTA) -> torch.Tensor:
    return torch.where(d < delta, 0.5 * d * d / delta, d - 0.5 * delta)


def emd_loss(
    pred: torch.Tensor, target: torch.Tensor, weight_pred: torch.Tensor, weight_target: torch.Tensor
) -> torch.Tensor:
    """Mean (Huber) distance over the exact optimal bijection of each sample (no gradient through
    the matching); each matched pair weighs max(weight of its two points)."""
    b = pred.shape[0]
    with torch.no_grad():
        cost = torch.cdist(pred.detach().float(), target.float()).cpu().numpy()
        perms = np.stack([assignment(cost[i]) for i in range(b)])
    perm = torch.from_numpy(perms).to(pred.device)
    matched = torch.gather(target, 1, perm.unsqueeze(-1).expand(-1, -1, 3))
    w = torch.maximum(weight_pred, torch.gather(weight_target, 1, perm))
    d = (pred - matched).norm(dim=-1)
    return (w * huber(d)).sum() / w.sum()


def chamfer_loss(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Differentiable Chamfer distance between (M, 3) and (K, 3): the sum of the two directions'
    mean nearest-neighbour distances (test-time refinement, where no correspondences exist)."""
    d = torch.cdist(a, b)
    return d.min(dim=1).values.mean() + d.min(dim=0).values.mean()


def epe_loss(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Weighted mean (Huber) end-point distance (needs the generator's point correspondences)."""
    d = (pred - target).norm(dim=-1)
    return (weight * huber(d)).sum() / weight.sum()
