"""The classical baseline: a screw motion fitted to the two frames, scaled to φ3.

No learning. Points of I1 farther than the sampling spacing from I2 are the moving part; its
rigid motion from φ1 to φ2 is fitted by searching hinge axes (the rotation angle taken from φ in
radians) and a pure slide, refined by trimmed ICP; the motion becomes a screw (axis, angle, pitch)
and is scaled by s = (φ3 - φ1) / (φ2 - φ1). With several joints, the moving points are clustered,
one screw is fitted per cluster and each cluster takes the joint whose Δφ fits its motion best.
"""
from __future__ import annotations

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from .metrics import kabsch


def fibonacci_directions(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5 ** 0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


def _trimmed(d: np.ndarray, keep: float = 0.8) -> float:
    return float(np.sort(d)[: max(1, int(keep * len(d)))].mean())


def _fit_translation(src: np.ndarray, tree: cKDTree, target: np.ndarray, rot: np.ndarray, iters: int = 6):
    """Best translation for a fixed rotation by nearest-neighbour iterations; returns (t, score)."""
    moved = src @ rot.T
    t = target.mean(0) - moved.mean(0)
    for _ in range(iters):
        d, j = tree.query(moved + t)
        t = t + (target[j] - (moved + t)).mean(0)
    return t, _trimmed(tree.query(moved + t)[0])


def fit_rigid(src: np.ndarray, dst: np.ndarray, angles: list[float], directions: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) moving the point set src onto dst (no correspondences) by a search over rotation
    axes at the given angles (0 included: a slide), then trimmed ICP."""
    tree = cKDTree(dst)
    best = (np.inf, np.eye(3), dst.mean(0) - src.mean(0))
    candidates = [np.eye(3)] + [Rotation.from_rotvec(a * ang).as_matrix() for ang in angles if abs(ang) > 1e-6
                                for a in fibonacci_directions(directions)]
    for rot in candidates:
        t, score = _fit_translation(src, tree, dst, rot)
        if score < best[0]:
            best = (score, rot, t)
    _, rot, t = best
    for _ in range(15):  # trimmed ICP refinement
        moved = src @ rot.T + t
        d, j = tree.query(moved)
        keep = d <= np.quantile(d, 0.8)
        rot, t = kabsch(src[keep], dst[j[keep]])
    return rot, t


def screw_power(rot: np.ndarray, t: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion (R, t) raised to the real power s along its screw axis."""
    w = Rotation.from_matrix(rot).as_rotvec()
    theta = np.linalg.norm(w)
    if theta < 1e-8:
        return np.eye(3), s * t
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / theta
    # t = V(theta) v for the twist (w, v); the power s has twist (s w, s v).
    v = np.linalg.solve(np.eye(3) + (1 - np.cos(theta)) / theta * k + (theta - np.sin(theta)) / theta * (k @ k), t)
    ts = s * theta
    t_s = (s * np.eye(3) + (1 - np.cos(ts)) / theta * k + (ts - np.sin(ts)) / theta * (k @ k)) @ v
    return Rotation.from_rotvec(w * s).as_matrix(), t_s


def moving_mask(points1: np.ndarray, points2: np.ndarray, factor: float = 3.0) -> np.ndarray:
    """Points of I1 farther from I2 than `factor` times I1's own median point spacing."""
    spacing = np.median(cKDTree(points1).query(points1, k=2)[0][:, 1])
    return cKDTree(points2).query(points1)[0] > factor * spacing


def screw_fit_predict(points1: np.ndarray, pose1: np.ndarray, points2: np.ndarray, pose2: np.ndarray,
                      poses3: np.ndarray, prismatic: np.ndarray | None = None, angles_known: bool = True) -> np.ndarray:
    """I1 moved to each row of poses3 (Q, J): (Q, N, 3). Revolute Δφ in radians sets the search
    angle; with angles_known=False (φ as a fraction of the range, say) angles are searched."""
    pose1, pose2 = np.atleast_1d(pose1).astype(float), np.atleast_1d(pose2).astype(float)
    poses3 = np.atleast_2d(poses3).astype(float)
    prismatic = np.zeros(len(pose1), bool) if prismatic is None else np.asarray(prismatic, bool)
    out = np.repeat(points1[None].astype(float), len(poses3), axis=0)
    mov1 = moving_mask(points1, points2)
    mov2 = moving_mask(points2, points1)
    if mov1.sum() < 10 or mov2.sum() < 10:
        return out
    moving_joints = np.flatnonzero(np.abs(pose2 - pose1) > 1e-9)
    k = max(1, len(moving_joints))
    src_all, dst_all = points1[mov1], points2[mov2]
    if k > 1:
        _, lab1 = kmeans2(src_all, k, seed=0, minit="++")
        _, lab2 = kmeans2(dst_all, k, seed=0, minit="++")
    else:
        lab1, lab2 = np.zeros(len(src_all), int), np.zeros(len(dst_all), int)
    search = [-2.0, -1.5, -1.0, -0.6, -0.3, 0.3, 0.6, 1.0, 1.5, 2.0]
    fits = []
    for c in range(k):
        src = src_all[lab1 == c]
        if len(src) < 5:
            fits.append(None)
            continue
        # the cluster of I2 nearest to this one (cluster labels of the two frames are unrelated)
        centres2 = [dst_all[lab2 == c2].mean(0) if (lab2 == c2).any() else np.full(3, np.inf) for c2 in range(k)]
        dst = dst_all[lab2 == int(np.argmin([np.linalg.norm(src.mean(0) - m) for m in centres2]))]
        angles = sorted({float(abs(pose2[j] - pose1[j])) for j in moving_joints if not prismatic[j]}) if angles_known else search
        angles = [sgn * a for a in angles for sgn in (1, -1)] if angles_known else angles
        fits.append(fit_rigid(src, dst, angles))
    # each cluster takes the joint whose Δφ best explains its fitted motion
    cost = np.zeros((k, k))
    for c, fit in enumerate(fits):
        for i, j in enumerate(moving_joints[:k] if len(moving_joints) else [0]):
            if fit is None:
                continue
            angle = np.linalg.norm(Rotation.from_matrix(fit[0]).as_rotvec())
            delta = abs(pose2[j] - pose1[j]) if len(moving_joints) else 0.0
            cost[c, i] = abs(np.linalg.norm(fit[1]) - delta) if prismatic[j] else abs(angle - delta)
    rows, cols = linear_sum_assignment(cost)
    idx_moving = np.flatnonzero(mov1)
    for c, i in zip(rows, cols):
        if fits[c] is None or not len(moving_joints):
            continue
        j = moving_joints[i]
        sel = idx_moving[lab1 == c]
        for q, p3 in enumerate(poses3):
            s = (p3[j] - pose1[j]) / (pose2[j] - pose1[j])
            rot, t = screw_power(*fits[c], s)
            out[q, sel] = points1[sel] @ rot.T + t
    return out
