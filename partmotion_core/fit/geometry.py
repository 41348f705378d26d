"""The fit's geometry: rigid motions as (R, t), clouds with their trees, normals and spacing,
distances to a cloud's surface, and the small vector helpers the fit's steps use."""

from __future__ import annotations

import threading

import numpy as np
from scipy.spatial import cKDTree

from partmotion_core.fit.visibility import UNKNOWN_SPACINGS, View
from partmotion_core.rigid import rotation_angle_deg

NORMAL_NEIGHBOURS = 12


def estimate_normals(points: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals by local PCA: the least-variance direction of each point's neighbours (idx,
    (N, k) from a tree query, itself first), and whether that neighbourhood is flat (its least
    variance a tenth of the next or less; on a part thinner than a few spacings the neighbours
    span both faces and the normal says little)."""
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    vals, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    return vecs[:, :, 0], vals[:, 0] <= 0.1 * vals[:, 1]


def box_axes(points: np.ndarray, step_deg: float = 1.0) -> np.ndarray:
    """The edge directions of a part's box (3, 3): its least-variance direction (a panel's normal)
    and, in the plane across it, the two that make the smallest bounding rectangle (a panel's
    edges, which a rectangle's principal directions miss where it is nearly square)."""
    centred = points - points.mean(0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    t = np.radians(np.arange(0.0, 90.0, step_deg))
    u = np.cos(t)[:, None] * vt[0] + np.sin(t)[:, None] * vt[1]  # candidate first edges
    v = np.cos(t)[:, None] * vt[1] - np.sin(t)[:, None] * vt[0]
    area = np.ptp(centred @ u.T, axis=0) * np.ptp(centred @ v.T, axis=0)
    k = int(np.argmin(area))
    return np.stack([u[k], v[k], vt[2]])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors (np.cross costs more than the fit's small steps)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def tangent_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to the unit vector u and to each other."""
    e1 = cross(u, np.array([1.0, 0, 0]) if abs(u[0]) < 0.9 else np.array([0, 1.0, 0]))
    e1 /= np.linalg.norm(e1)
    return e1, cross(u, e1)


def hinge_pivot(rot: np.ndarray, t: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The pivot c of x -> R (x - c) + c = R x + t: (I - R) c = t by least squares (the component
    along the axis is free), taken on the plane through the origin perpendicular to the axis."""
    (pivot,) = hinge_pivots(rot, t[None], axis)
    return pivot


def hinge_pivots(rot: np.ndarray, t: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """hinge_pivot for several t (L, 3) with one rotation: one least-squares solve for them all."""
    c, *_ = np.linalg.lstsq(np.eye(3) - rot, t.T, rcond=None)
    c = c.T
    return c - np.outer(c @ axis, axis)


VOTE_MIN_ANGLE = 0.35  # rad: below it (I - R) amplifies a pair's spacing error past a pivot's use
VOTE_SEEDS = 1000  # the first cloud's seeds that vote, each paired with the second's at its height


def voted_pivots(
    rot: np.ndarray, axis: np.ndarray, seeds1: np.ndarray, seeds2: np.ndarray, gap: float, n: int
) -> np.ndarray:
    """Up to n pivots (n, 3) of a hinge of known axis and rotation that the most seeds (points of
    each cloud that staying cannot explain) vote for: each pair at one height along the axis (a
    turn keeps it) votes for the c with (I - R) c = x2 - R x1 in the plane, and a bin of one
    spacing counts the first cloud's seeds voting in it, not their pairs (a large part turned
    wrong piles up pairs along its own lines). None (0, 3) below VOTE_MIN_ANGLE."""
    if np.radians(rotation_angle_deg(rot, np.eye(3))) < VOTE_MIN_ANGLE or len(seeds1) < 2 or len(seeds2) < 2:
        return np.zeros((0, 3))
    # the first cloud's seeds thinned, the second's whole: a seed's own image lies within a
    # spacing of one of them only where they are dense
    s1 = seeds1[np.random.default_rng(0).permutation(len(seeds1))[:VOTE_SEEDS]]
    plane = np.stack(tangent_basis(axis))
    # the pairs at one height: each seed of the first with the second's in its band, by sorting
    h2 = seeds2 @ axis
    order = np.argsort(h2)
    lo, hi = np.searchsorted(h2[order], s1 @ axis - 2 * gap), np.searchsorted(h2[order], s1 @ axis + 2 * gap)
    i = np.repeat(np.arange(len(s1)), hi - lo)
    j = order[lo[i] + np.arange(len(i)) - np.repeat(np.cumsum(hi - lo) - (hi - lo), hi - lo)]
    turn = plane @ rot @ plane.T
    c = np.linalg.solve(np.eye(2) - turn, (seeds2[j] @ plane.T - s1[i] @ plane.T @ turn.T).T).T
    if len(c) == 0:
        return np.zeros((0, 3))
    cell = np.floor((c - c.min(0)) / gap).astype(np.int64)
    width = cell[:, 1].max() + 1
    bins = cell[:, 0] * width + cell[:, 1]
    keys, counts = np.unique(np.unique(bins * len(s1) + i) // len(s1), return_counts=True)
    peaks = keys[np.argsort(-counts, kind="stable")[:n]]
    return (c.min(0) + (np.column_stack([peaks // width, peaks % width]) + 0.5) * gap) @ plane


def axis_point(pivot: np.ndarray, axis: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The point of the line (pivot, axis) closest to `near`."""
    return pivot + axis * float((near - pivot) @ axis)


def cauchy(r: np.ndarray, sigma: float) -> np.ndarray:
    return np.log1p((r / sigma) ** 2)


def at_most(mask: np.ndarray, n: int) -> np.ndarray:
    """mask with at most n of its points kept, spread evenly over them (deterministic)."""
    idx = np.flatnonzero(mask)
    if len(idx) <= n:
        return mask
    out = np.zeros_like(mask)
    out[idx[np.linspace(0, len(idx) - 1, n).astype(int)]] = True
    return out


def flood(points: np.ndarray, seeds: np.ndarray, candidates: np.ndarray, radius: float) -> np.ndarray:
    """seeds grown through the candidate points within `radius` of what is already grown."""
    grown = seeds.copy()
    cand = np.flatnonzero(candidates & ~seeds)
    front = np.flatnonzero(seeds)
    while cand.size and front.size:
        d, _ = cKDTree(points[front]).query(points[cand], distance_upper_bound=radius)
        near = d < np.inf
        front = cand[near]
        grown[front] = True
        cand = cand[~near]
    return grown


CAP_SPACINGS = 4.0  # surface_distance's bounded search: spacings beyond the largest local spacing


class Cloud:
    """A cloud with its tree, normals and spacing, and trees of its labelled subsets; with the
    viewpoint of the sensor that took it (a single view), what that sensor could see."""

    def __init__(self, points: np.ndarray, viewpoint: np.ndarray | None = None):
        self.points = points
        self.viewpoint = viewpoint
        self.tree = cKDTree(points)
        # one neighbour query for the normals, the median spacing and the local one
        dist, idx = self.tree.query(points, k=min(NORMAL_NEIGHBOURS, len(points)))
        self.normals, self.flat = estimate_normals(points, idx)
        self.gap = float(np.median(dist[:, 1]))  # the distance to the nearest other point
        # the local spacing at each point (its third neighbour's distance): samplings are
        # sparser on some surfaces than the median, and a point that far from its match is
        # still on the surface
        self.local = np.maximum(dist[:, min(4, len(points)) - 1], self.gap)
        self.local_max = float(self.local.max())
        # None: no viewpoint given (a whole cloud, or views merged): every surface taken as seen
        self.view = None if viewpoint is None else View(points, viewpoint, self.gap, self.local)
        self._hidden: dict[int, tuple[Cloud, np.ndarray]] = {}
        self._subsets: dict[bytes, tuple[np.ndarray, cKDTree]] = {}
        self._lock = threading.Lock()  # the starts of one joint are fitted in parallel

    def hidden(self, other: Cloud) -> np.ndarray:
        """Which points of the other frame's cloud this cloud's sensor could not see (they lie
        behind its surface); none where this cloud has no view."""
        with self._lock:
            seen, mask = self._hidden.get(id(other), (None, None))
        if seen is not other:  # keyed by identity: the cloud is kept beside its mask
            mask = np.zeros(len(other.points), bool) if self.view is None else self.view.hidden(other.points)
            with self._lock:
                self._hidden[id(other)] = (other, mask)
        return mask

    def subset_tree(self, subset: np.ndarray) -> tuple[np.ndarray, cKDTree]:
        """(indices, tree) of a subset; the few subsets one EM round asks for again are cached."""
        key = np.packbits(subset).tobytes()
        with self._lock:
            found = self._subsets.get(key)
        if found is None:
            idx = np.flatnonzero(subset)
            found = (idx, cKDTree(self.points[idx]))
            with self._lock:
                if len(self._subsets) >= 8:
                    self._subsets.pop(next(iter(self._subsets)))
                self._subsets[key] = found
        return found

    def nearest(
        self, x: np.ndarray, subset: np.ndarray | None = None, bound: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance and index of each point's nearest neighbour in this cloud or a subset of it;
        with a bound, inf (and an index of no meaning) where none lies closer than it."""
        if subset is None or subset.all():
            d, j = self.tree.query(x, distance_upper_bound=bound)
            return d, np.minimum(j, len(self.points) - 1)
        idx, tree = self.subset_tree(subset)
        d, j = tree.query(x, distance_upper_bound=bound)
        return d, idx[np.minimum(j, len(idx) - 1)]

    def surface_distance(
        self, x: np.ndarray, subset: np.ndarray | None = None, cap: np.ndarray | None = None
    ) -> np.ndarray:
        """Distance of x to this cloud's surface (or a subset of it): point-to-plane near the
        surface, growing with the point distance beyond the local spacing.
        With cap (per point of x), a distance above its cap may come back as inf: the tree search
        is then bounded, which is cheaper where many points land far from the surface (a wrong
        motion's static points)."""
        if subset is not None and not subset.any():
            return np.full(len(x), np.inf)
        if cap is None:
            d, j = self.nearest(x, subset)
            far = None
        else:
            # a point with no neighbour within the bound lies at least bound - max(local) off the
            # surface: searched again in full only where its cap is beyond that
            reach = CAP_SPACINGS * self.gap
            d, j = self.nearest(x, subset, reach + self.local_max)
            far = ~np.isfinite(d)
            again = far & (cap >= reach)
            if again.any():
                d[again], j[again] = self.nearest(x[again], subset)
                far &= ~again
        plane = np.abs(np.einsum("ij,ij->i", x - self.points[j], self.normals[j]))
        out = np.sqrt(plane**2 + np.maximum(0.0, d - self.local[j]) ** 2)
        if far is not None:
            out[far] = np.inf
        return out


def staying_cost(cloud: Cloud, other: Cloud, distance: np.ndarray) -> np.ndarray:
    """The cost of cloud's points staying put, from their distance to the other cloud's surface:
    where the other frame's sensor could not see a point (it lay behind what that frame saw), the
    distance says nothing of motion, and the cost is at most UNKNOWN_SPACINGS spacings."""
    cap = UNKNOWN_SPACINGS * max(cloud.gap, other.gap)
    return np.where(other.hidden(cloud), np.minimum(distance, cap), distance)


def as_cloud(points: np.ndarray | Cloud) -> Cloud:
    """The Cloud of points (built once where a caller judges the pair too), or the Cloud itself."""
    return points if isinstance(points, Cloud) else Cloud(np.asarray(points, float))
