"""The classical axis search: free rigid motions fitted to the two frames, the start of the
screw-fit method (partmotion_core.fit.articulation finishes it with a motion that obeys the joint).

No learning. Points of I1 farther than three point spacings from I2 seed the moving part; its
rigid motion from φ1 to φ2 is fitted by searching hinge axes (the rotation angle taken from φ in
radians) and a pure slide, refined by trimmed ICP. With several joints the fits run one after
another on the seeds still unexplained. Every point of I1 then joins the fitted motion that
carries it closest onto I2 (or stays static). `screw_power` raises such a motion to a real power
along its screw axis.
Known weak spots: a drawer sliding along its own walls leaves few seeds, and two doors on one
hinge line with similar Δφ are hard to tell apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from partmotion_core.fit.geometry import at_most
from partmotion_core.fit.joints import moved_joints
from partmotion_core.rigid import MOVED_SPACINGS, kabsch, nearest_distance, spacing


def fibonacci_directions(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


# rotations (or slides) searched together: one tree query per step for all of them (scipy's
# workers, threads started per query, slowed the node's encode: docs/design.md)
SEARCH_CHUNK = 64
# The searches score every rotation (slide) on SEARCH_POINTS of the seeds, spread evenly over
# them, then the best FINALISTS again on all of them: most candidates are far off, and scoring
# them on every seed was nine tenths of the screw fit's time; eight finalists lost a cabinet's
# later joints seen from a fixed camera, thirty-two do not (docs/design.md)
SEARCH_POINTS, FINALISTS = 256, 32


def _chunks(n: int) -> list[slice]:
    return [slice(k, k + SEARCH_CHUNK) for k in range(0, n, SEARCH_CHUNK)]


def _fit_translations(
    src: np.ndarray, tree: cKDTree, target: np.ndarray, rots: np.ndarray, iters: int = 6, keep: float = 0.8
) -> tuple[np.ndarray, np.ndarray]:
    """Best translation for each fixed rotation (C, 3, 3) by nearest-neighbour iterations; returns
    (t (C, 3), score (C,)), the score the mean of the closest `keep` share of the distances."""
    moved = src @ rots.transpose(0, 2, 1)
    t = target.mean(0) - moved.mean(1)
    for _ in range(iters):
        x = moved + t[:, None]
        _, j = tree.query(x.reshape(-1, 3))
        j = j.reshape(x.shape[:2])
        t = t + (target[j] - x).mean(1)
    return t, _trimmed_scores(moved, tree, t, keep)


def _trimmed_scores(src: np.ndarray, tree: cKDTree, shifts: np.ndarray, keep: float) -> np.ndarray:
    """For each shift (C, 3) of src ((S, 3), or (C, S, 3): one set per shift), the mean of the
    closest `keep` share of the distances to the tree's points."""
    x = src + shifts[:, None]
    d = np.sort(nearest_distance(tree, x.reshape(-1, 3)).reshape(len(shifts), -1), axis=1)
    return d[:, : max(1, int(keep * x.shape[1]))].mean(1)


def fit_rigid(
    src: np.ndarray, dst: np.ndarray, angles: list[float], directions: int = 256, keep: float = 0.8
) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) moving the point set src onto dst (no correspondences) by a search over rotation
    axes at the given angles (0 included: a slide), scored on the best `keep` share of the
    points, then trimmed ICP."""
    tree = cKDTree(dst)
    rots = np.concatenate(
        [np.eye(3)[None]]
        + [
            Rotation.from_rotvec(fibonacci_directions(directions) * ang).as_matrix()
            for ang in angles
            if abs(ang) > 1e-6
        ]
    )
    probe = _probe(src)
    found = [_fit_translations(probe, tree, dst, rots[c], keep=keep) for c in _chunks(len(rots))]
    rots = rots[_finalists(np.concatenate([score for _, score in found]))]
    t, score = _fit_translations(src, tree, dst, rots, keep=keep)
    best = int(np.argmin(score))  # the first of equal scores, as a strict < in order keeps
    return refine_rigid(src, tree, dst, rots[best], t[best], keep)


def _probe(src: np.ndarray) -> np.ndarray:
    """The SEARCH_POINTS seeds (or all, if fewer) that every candidate is scored on."""
    return src[at_most(np.ones(len(src), bool), SEARCH_POINTS)]


def _finalists(scores: np.ndarray) -> np.ndarray:
    """Indices of the FINALISTS lowest scores, in their original order (ties keep the first)."""
    return np.sort(np.argsort(scores, kind="stable")[:FINALISTS])


def fit_slide(
    src: np.ndarray, dst: np.ndarray, length: float, directions: int = 1024, keep: float = 0.8
) -> tuple[np.ndarray, np.ndarray]:
    """(I, t) with |t| = length (a prismatic joint's Δφ in metres) moving src onto dst: a search
    over slide directions. No ICP after it, which would pull t towards the seeds' mean shift."""
    tree = cKDTree(dst)
    shifts = length * fibonacci_directions(directions)
    probe = _probe(src)
    scores = np.concatenate([_trimmed_scores(probe, tree, shifts[c], keep) for c in _chunks(directions)])
    shifts = shifts[_finalists(scores)]
    return np.eye(3), shifts[int(np.argmin(_trimmed_scores(src, tree, shifts, keep)))]


def refine_rigid(
    src: np.ndarray,
    tree: cKDTree,
    dst: np.ndarray,
    rot: np.ndarray,
    t: np.ndarray,
    keep: float = 0.8,
    iters: int = 15,
) -> tuple[np.ndarray, np.ndarray]:
    """Trimmed ICP from (rot, t): each step fits Kabsch to the closest `keep` share of the pairs."""
    for _ in range(iters):
        d, j = tree.query(src @ rot.T + t)
        inlier = d <= np.quantile(d, keep)
        rot, t = kabsch(src[inlier], dst[j[inlier]])
    return rot, t


def screw_power(rot: np.ndarray, t: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion (R, t) raised to the real power s along its screw axis."""
    w = Rotation.from_matrix(rot).as_rotvec()
    theta = np.linalg.norm(w)
    if theta < 1e-8:
        return np.eye(3), s * t
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / theta
    # t = V(theta) v for the twist (w, v); the power s has twist (s w, s v).
    v = np.linalg.solve(
        np.eye(3) + (1 - np.cos(theta)) / theta * k + (theta - np.sin(theta)) / theta * (k @ k), t
    )
    ts = s * theta
    t_s = (s * np.eye(3) + (1 - np.cos(ts)) / theta * k + (ts - np.sin(ts)) / theta * (k @ k)) @ v
    return Rotation.from_rotvec(w * s).as_matrix(), t_s


def moving_mask(points1: np.ndarray, points2: np.ndarray, factor: float = MOVED_SPACINGS) -> np.ndarray:
    """Points of I1 farther from I2 than `factor` times I1's own median point spacing."""
    return nearest_distance(cKDTree(points2), points1) > factor * spacing(points1)


@dataclass
class ScrewFit:
    """Rigid motions fitted between the two frames, one per moving joint, and I1's segmentation.

    part[i] is the index into `motions` of the part point i of I1 belongs to, -1 for static."""

    pose1: np.ndarray
    pose2: np.ndarray
    motions: list[tuple[int, np.ndarray, np.ndarray]]  # (joint, R, t) from φ1 to φ2
    part: np.ndarray


def fit_screws(
    points1: np.ndarray,
    pose1: np.ndarray,
    points2: np.ndarray,
    pose2: np.ndarray,
    prismatic: np.ndarray | None = None,
    angles_known: bool = True,
) -> ScrewFit:
    """Fit one rigid motion per moving joint between the frames and segment I1 by them.

    Seeds are the points of I1 far from I2. Joints are fitted one after another, each on the seeds
    the earlier fits do not explain (the largest |Δφ| first), and each fit is assigned the joint whose
    Δφ matches its angle (revolute) or length (prismatic). Then every point of I1 joins the motion
    that carries it closest onto I2, or stays static unless a motion beats staying by a spacing:
    points near a hinge, which barely move, are thereby no longer left behind."""
    pose1, pose2 = np.atleast_1d(pose1).astype(float), np.atleast_1d(pose2).astype(float)
    prismatic = np.zeros(len(pose1), bool) if prismatic is None else np.asarray(prismatic, bool)
    joints = moved_joints(pose1, pose2)
    tree2, gap = cKDTree(points2), spacing(points1)
    stay = nearest_distance(tree2, points1)  # each point's distance to I2 if it did not move
    seeds, targets = points1[stay > MOVED_SPACINGS * gap], points2[moving_mask(points2, points1)]
    if len(joints) == 0 or len(seeds) < 10 or len(targets) < 10:
        return ScrewFit(pose1, pose2, [], np.full(len(points1), -1))
    tree_t = cKDTree(targets)
    search = [-2.0, -1.5, -1.0, -0.6, -0.3, 0.3, 0.6, 1.0, 1.5, 2.0]
    # joints one after another, largest |Δφ| first, each on the seeds the earlier fits leave
    # unexplained and scored on the share of them its part could be
    fits, remaining = [], seeds
    order = sorted(joints, key=lambda j: -abs(pose2[j] - pose1[j]))
    for n, j in enumerate(order):
        if len(remaining) < 10:
            break
        delta, share = abs(pose2[j] - pose1[j]), 0.8 / (len(order) - n)
        if prismatic[j] and angles_known:
            rot, t = fit_slide(remaining, targets, delta, keep=share)
        else:
            rot, t = fit_rigid(remaining, targets, [delta, -delta] if angles_known else search, keep=share)
        fits.append((rot, t))
        remaining = remaining[nearest_distance(tree_t, remaining @ rot.T + t) > 2 * gap]
    # each fit takes the joint whose Δφ best explains its motion (free search: fits may swap)
    cost = np.zeros((len(fits), len(joints)))
    for f, (rot, t) in enumerate(fits):
        angle = np.linalg.norm(Rotation.from_matrix(rot).as_rotvec())
        for i, j in enumerate(joints):
            delta = abs(pose2[j] - pose1[j])
            cost[f, i] = abs(np.linalg.norm(t) - delta) if prismatic[j] else abs(angle - delta)
    rows, cols = linear_sum_assignment(cost)
    motions = [(int(joints[c]), *fits[r]) for r, c in zip(rows, cols)]
    moved = np.stack([nearest_distance(tree2, points1 @ rot.T + t) for _, rot, t in motions])
    best = moved.argmin(0)
    part = np.where(moved[best, np.arange(len(points1))] < stay - gap, best, -1)
    return ScrewFit(pose1, pose2, motions, part)
