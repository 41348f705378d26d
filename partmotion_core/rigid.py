"""Rigid geometry every layer shares (the data, the model's losses, the fits, the metrics):
motions as (R, t), rotations, Kabsch, a pair's canonical frame and its point spacing."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree


class Motion(NamedTuple):
    """x -> R x + t (a plain (R, t) pair reads as one too)."""

    rotation: np.ndarray
    translation: np.ndarray


MOVED_SPACINGS = 3.0  # a point farther than this many point spacings from the other frame has moved


IDENTITY = Motion(np.eye(3), np.zeros(3))


def move(x: np.ndarray, rt: Motion) -> np.ndarray:
    rot, t = rt
    return x @ rot.T + t


def inverse(rt: Motion) -> Motion:
    rot, t = rt
    return Motion(rot.T, -rot.T @ t)


def compose(outer: Motion, inner: Motion) -> Motion:
    """x -> outer(inner(x))."""
    (r1, t1), (r2, t2) = outer, inner
    return Motion(r1 @ r2, r1 @ t2 + t1)


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x, the matrix of v × , for vectors v (..., 3): (..., 3, 3)."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return out - np.swapaxes(out, -1, -2)


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix for a unit axis."""
    k = skew(np.asarray(axis, float))
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def rotations(w: np.ndarray) -> np.ndarray:
    """exp of rotation vectors w (S, 3): (S, 3, 3)."""
    angle = np.linalg.norm(w, axis=1)
    k = skew(w / np.maximum(angle, 1e-12)[:, None])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle of the rotation between a and b, degrees."""
    c = (np.trace(a @ b.T) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def kabsch(src: np.ndarray, dst: np.ndarray) -> Motion:
    """Rigid (R, t) minimising |R src + t - dst|²."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return Motion(r, cd - r @ cs)


def canonical_frame(points1: np.ndarray, points2: np.ndarray) -> tuple[np.ndarray, float]:
    """(center, scale) of the canonical frame of a pair: the centre of the bounding box of
    I1 ∪ I2 and its largest extent; canonical = (x - center) / scale."""
    both = np.concatenate([points1, points2])
    lo, hi = both.min(axis=0), both.max(axis=0)
    return (lo + hi) / 2, float((hi - lo).max())


def nearest_distance(tree: cKDTree, x: np.ndarray) -> np.ndarray:
    """Each point of x's distance to the nearest point of the tree's."""
    d, _ = tree.query(x)
    return d


def spacing(points: np.ndarray) -> float:
    """Median distance from a point to its nearest neighbour."""
    dist, _ = cKDTree(points).query(points, k=2)
    return float(np.median(dist[:, 1]))
