"""The articulation fit: per moving joint a motion that obeys what a joint is, and I1's part labels.

A revolute joint turns its part by exactly rate·Δφ about an axis through a pivot, with no slide
along the axis; a prismatic joint slides it by rate·Δφ along a direction. With the joint's units
known (radians, metres) the rate is 1 and only the axis and the pivot are free: 4 degrees of
freedom for a hinge, 2 for a slide, not the 6 of a free rigid fit, whose angle and pitch drift.

The fit alternates (EM) between
  * labels: each point of either cloud is explained as static (it lies on the other cloud) or as
    moving (moved by the joint, forwards for I1 and backwards for I2, it lies on the other
    cloud's moving part) and takes the better explanation. Points explained about as well both
    ways (a drawer's walls sliding within their own planes, the points near a hinge) join the
    part when they lie inside the clearly moving part's extent and are connected to it;
  * motion: Gauss–Newton on a robust (Cauchy) loss of point-to-plane distances (normals by local
    PCA), the point distance beyond the local spacing and a small point-to-point term, over both
    directions; the Cauchy weights keep occlusion and the surface a part shows in one frame only
    from pulling it,
until the motion stops changing. A few starts are refined and the lowest final loss wins.
Several joints are fitted one after another, the largest |Δφ| first, then each once more with the
others at their fits. Initial guesses come from the learned model's decoded screws
(`guesses_from_decoded_screws`) or the classical axis search (`guess_from_rigid` of its motions).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from partmotion_core.data.articulated import rotation_about
from partmotion_core.fit.screw_fit import spacing

REVOLUTE, PRISMATIC = "revolute", "prismatic"
MIN_PART_POINTS = 30  # a moving part with fewer points than this is not a part: the fit falls back
MIN_CLEAR_POINTS = 12  # nor a motion that explains fewer points than this that staying put cannot
POINT_WEIGHT = 0.1  # share of the point-to-point term beside the point-to-plane one
OUTER_ITERS, INNER_ITERS = 12, 6  # EM rounds; Gauss–Newton steps per round
GN_POINTS = 400  # steering points per direction a Gauss–Newton step uses (4 or 2 unknowns)
SCORE_POINTS = 512  # points per cloud the one-shot scores of the starts use
HYPOTHESES_REFINED = 2  # starts refined in full: the guess and the best other by a one-shot score
# With the rate free, a Gauss–Newton step on a nearly flat rate direction can be huge and exp() of
# it overflow: a step changes the log-rate by at most RATE_STEP, and the rate stays in RATE_LIMITS.
RATE_STEP = 1.0
RATE_LIMITS = (1e-4, 1e4)


@dataclass
class JointMotion:
    """One joint's fitted motion, in the clouds' frame. pivot: a point on the axis (for a slide, a
    point of the part). rate: the motion per unit of φ that the two frames show with the
    magnitude left free (near 1.0 when the joint's units are radians or metres); scale: the rate
    the predictions use (1.0 when the units are known)."""

    joint: int
    type: str
    axis: np.ndarray
    pivot: np.ndarray
    scale: float = 1.0
    rate: float = 1.0
    residual: float = float("nan")  # robust loss per point of the fit, in units of the point spacing
    points: int = 0  # points of I1 on the part
    extent: float = 0.0  # the part's largest extent
    fallback: bool = False  # the fit failed and this is the initial guess
    # where the first frame's pose lies from the one told, as the frames show it (noisy readings,
    # units known): half the gap between the told and the seen motion, the noise split evenly
    shift: float = 0.0

    def transform(self, dphi: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of the motion by dphi units of the joint (from the told first pose): x -> R x + t."""
        amount = self.scale * (dphi - self.shift)
        if self.type == PRISMATIC:
            return np.eye(3), amount * self.axis
        rot = rotation_about(self.axis, amount)
        return rot, self.pivot - rot @ self.pivot


@dataclass
class InitialGuess:
    """Where a joint's fit starts: a unit axis (slide direction), a pivot and optionally the part's
    points of I1 (a boolean mask over the fit's points) and the rate."""

    joint: int
    type: str
    axis: np.ndarray
    pivot: np.ndarray
    mask: np.ndarray | None = None
    scale: float = 1.0


@dataclass
class Articulation:
    """The fitted joints and the part label of every point of I1: 0 static, j + 1 moved by the
    joint with index j in the pose vectors."""

    pose1: np.ndarray
    pose2: np.ndarray
    joints: list[JointMotion]
    labels: np.ndarray
    notes: list[str] = field(default_factory=list)

    def predict(
        self, points1: np.ndarray, poses3: np.ndarray, labels: np.ndarray | None = None
    ) -> np.ndarray:
        """points1 (I1, or a cloud whose labels are given) moved to each row of poses3: (Q, N, 3)."""
        labels = self.labels if labels is None else labels
        poses3 = np.atleast_2d(np.asarray(poses3, dtype=float))
        out = np.repeat(points1[None].astype(float), len(poses3), axis=0)
        for jm in self.joints:
            sel = labels == jm.joint + 1
            for q, p3 in enumerate(poses3):
                rot, t = jm.transform(p3[jm.joint] - self.pose1[jm.joint])
                out[q, sel] = points1[sel] @ rot.T + t
        return out


@dataclass
class EstimatedJoint:
    """One moving joint as the Predictor API gives it (`p.articulation(state)`), in the clouds' frame.

    joint: its index in the pose vectors. type: "revolute" or "prismatic". axis: unit axis (for a
    slide, its direction), the motion positive about or along it as φ grows. pivot: a point on the
    axis (for a slide, a point of the part). rate: the motion per unit of φ that the two frames
    show with the magnitude left free (rad per rad, m per m: near 1.0 when the joint's units are
    what the method was told). residual: the fit's robust loss per point in point spacings (NaN
    where nothing was fitted: the model alone). points, extent: the moving part's size in I1
    (points; its largest extent). fallback: the fit failed and this is its start. labels: (N1,)
    part label of every point of I1, 0 static, j + 1 moved by joint j (one array, shared by the
    pair's joints)."""

    joint: int
    type: str
    axis: np.ndarray
    pivot: np.ndarray
    rate: float
    residual: float
    points: int
    extent: float
    fallback: bool
    labels: np.ndarray


def estimated_joint(
    cloud1: np.ndarray,
    labels: np.ndarray,
    joint: int,
    type: str,
    axis: np.ndarray,
    pivot: np.ndarray,
    rate: float,
    residual: float = float("nan"),
    fallback: bool = False,
) -> EstimatedJoint:
    """An EstimatedJoint, its part's size measured on cloud1's points labelled joint + 1."""
    part = cloud1[labels == joint + 1]
    extent = float((part.max(0) - part.min(0)).max()) if len(part) else 0.0
    return EstimatedJoint(
        int(joint),
        type,
        np.array(axis, float),
        np.array(pivot, float),
        float(rate),
        float(residual),
        len(part),
        extent,
        bool(fallback),
        labels,
    )


# ---------------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------------
def estimate_normals(points: np.ndarray, k: int = 12) -> np.ndarray:
    """Unit normals by local PCA: the least-variance direction of each point's k neighbours."""
    _, idx = cKDTree(points).query(points, k=min(k, len(points)))
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    return vecs[:, :, 0]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors (np.cross costs more than the fit's small steps)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def tangent_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to the unit vector u and to each other."""
    e1 = _cross(u, np.array([1.0, 0, 0]) if abs(u[0]) < 0.9 else np.array([0, 1.0, 0]))
    e1 /= np.linalg.norm(e1)
    return e1, _cross(u, e1)


def hinge_pivot(rot: np.ndarray, t: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The pivot c of x -> R (x - c) + c = R x + t: (I - R) c = t by least squares (the component
    along the axis is free), taken on the plane through the origin perpendicular to the axis."""
    c = np.linalg.lstsq(np.eye(3) - rot, t, rcond=None)[0]
    return c - axis * (c @ axis)


def axis_point(pivot: np.ndarray, axis: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The point of the line (pivot, axis) closest to `near`."""
    return pivot + axis * float((near - pivot) @ axis)


def cauchy(r: np.ndarray, sigma: float) -> np.ndarray:
    return np.log1p((r / sigma) ** 2)


def _at_most(mask: np.ndarray, n: int) -> np.ndarray:
    """mask with at most n of its points kept, spread evenly over them (deterministic)."""
    idx = np.flatnonzero(mask)
    if len(idx) <= n:
        return mask
    out = np.zeros_like(mask)
    out[idx[np.linspace(0, len(idx) - 1, n).astype(int)]] = True
    return out


def _flood(points: np.ndarray, seeds: np.ndarray, candidates: np.ndarray, radius: float) -> np.ndarray:
    """seeds grown through the candidate points within `radius` of what is already grown."""
    grown = seeds.copy()
    cand = np.flatnonzero(candidates & ~seeds)
    front = np.flatnonzero(seeds)
    while cand.size and front.size:
        near = cKDTree(points[front]).query(points[cand], distance_upper_bound=radius)[0] < np.inf
        front = cand[near]
        grown[front] = True
        cand = cand[~near]
    return grown


class _Cloud:
    """A cloud with its tree, normals and spacing, and trees of its labelled subsets."""

    def __init__(self, points: np.ndarray):
        self.points = points
        self.normals = estimate_normals(points)
        self.tree = cKDTree(points)
        self.gap = spacing(points)
        # the local spacing at each point (its third neighbour's distance): samplings are
        # sparser on some surfaces than the median, and a point that far from its match is
        # still on the surface
        self.local = np.maximum(cKDTree(points).query(points, k=min(4, len(points)))[0][:, -1], self.gap)
        self._subsets: dict[bytes, tuple[np.ndarray, cKDTree]] = {}

    def subset_tree(self, subset: np.ndarray) -> tuple[np.ndarray, cKDTree]:
        """(indices, tree) of a subset; the few subsets one EM round asks for again are cached."""
        key = np.packbits(subset).tobytes()
        if key not in self._subsets:
            if len(self._subsets) >= 8:
                self._subsets.pop(next(iter(self._subsets)))
            idx = np.flatnonzero(subset)
            self._subsets[key] = (idx, cKDTree(self.points[idx]))
        return self._subsets[key]

    def nearest(self, x: np.ndarray, subset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Distance and index of each point's nearest neighbour in this cloud or a subset of it."""
        if subset is None or subset.all():
            return self.tree.query(x)
        idx, tree = self.subset_tree(subset)
        d, j = tree.query(x)
        return d, idx[j]

    def surface_distance(self, x: np.ndarray, subset: np.ndarray | None = None):
        """Distance of x to this cloud's surface (or a subset of it): point-to-plane near the
        surface, growing with the point distance beyond the local spacing. Returns (d, index)."""
        if subset is not None and not subset.any():
            return np.full(len(x), np.inf), np.zeros(len(x), int)
        d, j = self.nearest(x, subset)
        plane = np.abs(np.einsum("ij,ij->i", x - self.points[j], self.normals[j]))
        return np.sqrt(plane**2 + np.maximum(0.0, d - self.local[j]) ** 2), j


# ---------------------------------------------------------------------------------------------
# the motion's parameters
# ---------------------------------------------------------------------------------------------
@dataclass
class _Params:
    type: str
    axis: np.ndarray
    pivot: np.ndarray
    scale: float

    def perturbed(self, p: np.ndarray, free_scale: bool) -> _Params:
        """A step p in the tangent space: 2 for the axis, 2 for the pivot (hinge), 1 for the scale."""
        e1, e2 = tangent_basis(self.axis)
        axis = self.axis + p[0] * e1 + p[1] * e2
        axis = axis / np.linalg.norm(axis)
        pivot, k = self.pivot, 2
        if self.type == REVOLUTE:
            pivot = self.pivot + p[2] * e1 + p[3] * e2
            k = 4
        scale = self.scale
        if free_scale:
            scale = float(np.clip(scale * np.exp(np.clip(p[k], -RATE_STEP, RATE_STEP)), *RATE_LIMITS))
        return _Params(self.type, axis, pivot, scale)

    def dof(self, free_scale: bool) -> int:
        return (4 if self.type == REVOLUTE else 2) + int(free_scale)

    def motion(self, dphi: float) -> tuple[np.ndarray, np.ndarray]:
        return JointMotion(0, self.type, self.axis, self.pivot, self.scale).transform(dphi)


def _finite(params: _Params) -> bool:
    return bool(
        np.isfinite(params.axis).all() and np.isfinite(params.pivot).all() and np.isfinite(params.scale)
    )


def _move(x: np.ndarray, rt: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    return x @ rt[0].T + rt[1]


def _inverse(rt: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return rt[0].T, -rt[0].T @ rt[1]


# ---------------------------------------------------------------------------------------------
# the fit of one joint
# ---------------------------------------------------------------------------------------------
class _JointFit:
    """EM over the labels of both clouds and Gauss–Newton over one joint's parameters."""

    def __init__(
        self,
        c1: _Cloud,
        c2: _Cloud,
        active1: np.ndarray,
        active2: np.ndarray,
        dphi: float,
        free_scale: bool,
        others: list[tuple[_Params, float]] = (),
        deadline: float = float("inf"),
        rate_sigma: float | None = None,
    ):
        self.c1, self.c2, self.dphi, self.free_scale = c1, c2, dphi, free_scale
        # the rate's prior, N(1, rate_sigma²), from the told poses' noise; None: no prior (the
        # rate is fixed at 1, or, with free_scale, free)
        self.rate_sigma = rate_sigma
        self.deadline = deadline  # time.monotonic() past which EM stops with what it has
        self.active1, self.active2 = active1, active2  # points not yet explained by another joint
        self.gap = max(c1.gap, c2.gap)
        self.sigma = 1.5 * self.gap  # Cauchy scale: a point spacing and a half
        # The joints still to fit, at their initial guesses, explain points too: without them a
        # second door that moved would look like this joint's part (static cannot explain it).
        other1, other2 = np.full(len(c1.points), np.inf), np.full(len(c2.points), np.inf)
        for params, dphi_o in others:
            fwd = params.motion(dphi_o)
            other1 = np.minimum(other1, c2.surface_distance(_move(c1.points, fwd), active2)[0])
            other2 = np.minimum(other2, c1.surface_distance(_move(c2.points, _inverse(fwd)), active1)[0])
        # Staying put is measured against the whole other cloud (what is left to explain), so a
        # part's labels in one cloud cannot make the other's static points look moving (a hinge
        # post next to a door leaf); it does not depend on the motion, so it is measured once.
        self.stay1 = c2.surface_distance(c1.points, active2)[0]
        self.stay2 = c1.surface_distance(c2.points, active1)[0]
        self.static1, self.static2 = np.minimum(self.stay1, other1), np.minimum(self.stay2, other2)

    # --- labels ------------------------------------------------------------------------------
    def explain(self, params: _Params, mov1: np.ndarray | None, mov2: np.ndarray | None, others: bool = True):
        """Static and moving costs of every point of both clouds, against the other cloud's parts
        (the whole other cloud where no labels are known yet); "static" includes being explained
        by a joint still to fit."""
        fwd = params.motion(self.dphi)
        m2 = self.active2 if mov2 is None else self.active2 & mov2
        m1 = self.active1 if mov1 is None else self.active1 & mov1
        move1 = self.c2.surface_distance(_move(self.c1.points, fwd), m2)[0]
        move2 = self.c1.surface_distance(_move(self.c2.points, _inverse(fwd)), m1)[0]
        if others:
            return self.static1, move1, self.static2, move2
        return self.stay1, move1, self.stay2, move2

    def label(self, params: _Params, mov1, mov2, to_axis: bool = False):
        """(moving I1, moving I2, clearly moving I1, clearly moving I2). Only the clear movers
        steer the motion: the ambiguous ones are explained as well by staying, so they say little
        about it, and a hinge post taken in by the extent rule would pull the axis towards it.
        to_axis: a hinged part's extent reaches its axis (for the final labels only: during EM it
        let the static posts beside a door's hinge steer, 1.1° -> 2.8° off on a test door)."""
        stat1, move1, stat2, move2 = self.explain(params, mov1, mov2)
        fwd = params.motion(self.dphi)
        x2_in_1 = _move(self.c2.points, _inverse(fwd))  # I2 in the part's frame at φ1
        hinge = params if to_axis and params.type == REVOLUTE else None
        new1, clear1 = self._resolve(
            stat1, move1, self.c1.points, self.active1, self.c1.points, x2_in_1, stat2, move2, hinge
        )
        new2, clear2 = self._resolve(
            stat2, move2, x2_in_1, self.active2, self.c2.points, self.c1.points, stat1, move1, hinge
        )
        return new1, new2, clear1, clear2

    def _resolve(
        self, stat, move, x_part_frame, active, x_own, x_other_part_frame, stat_o, move_o, hinge=None
    ):
        """(moving, steering) labels of one cloud. Clear movers: the motion explains them a
        spacing better than staying. Grown from them through connected points (3 spacings) of
        two kinds: those explained about as well both ways that lie inside the clear part's
        extent (both clouds' clear movers, in the part's frame at φ1), and those that staying
        cannot explain (two spacings off) but the motion does not yet either. The latter steer
        the motion with the clear ones: without them a wrong axis keeps only the points it
        already fits, and EM stalls. A hinged part (hinge: its motion) reaches its axis, but the
        band next to the axis hardly moves and is never clear: with a hinge its extent is stretched
        to the axis within the part's plane (its two larger principal directions), not across it."""
        margin = self.gap
        clear = active & (move < stat - margin)
        if clear.sum() < 4:
            return clear, clear
        unexplained = active & ~clear & (stat > 2 * margin)
        ambiguous = active & (np.abs(move - stat) <= margin)
        part = np.concatenate([x_part_frame[clear], x_other_part_frame[move_o < stat_o - margin]])
        centre = part.mean(0)
        _, _, vt = np.linalg.svd(part - centre, full_matrices=False)
        local = (part - centre) @ vt.T
        # a robust box (a stray clear mover must not stretch it), half a spacing wider
        lo, hi = (
            np.percentile(local, 1, axis=0) - 0.5 * self.gap,
            np.percentile(local, 99, axis=0) + 0.5 * self.gap,
        )
        if hinge is not None:
            foot = (hinge.pivot + np.outer((part - hinge.pivot) @ hinge.axis, hinge.axis) - centre) @ vt[:2].T
            lo[:2], hi[:2] = (
                np.minimum(lo[:2], np.percentile(foot, 1, axis=0)),
                np.maximum(hi[:2], np.percentile(foot, 99, axis=0)),
            )
        cand_local = (x_part_frame - centre) @ vt.T
        inside = np.all((cand_local >= lo) & (cand_local <= hi), axis=1)
        moving = _flood(x_own, clear, (ambiguous & inside) | unexplained, 3 * self.gap)
        return moving, clear | (moving & unexplained)

    # --- loss -------------------------------------------------------------------------------
    def loss(self, params: _Params) -> float:
        """Robust cost per point of both clouds, each point taking its better explanation against
        the whole other cloud: free of the labels, so hypotheses with different parts compare."""
        stat1, move1, stat2, move2 = self.explain(params, None, None)
        a1, a2 = self.active1, self.active2
        d = np.concatenate([np.minimum(stat1, move1)[a1], np.minimum(stat2, move2)[a2]])
        return float(cauchy(d, self.sigma).mean())

    def clear_movers(self, params: _Params) -> int:
        """Points that only the motion explains (staying put leaves them two spacings farther from
        the other cloud), the fewer of the two clouds': a motion that explains none is no joint,
        however low its loss (the better of two explanations is never worse than staying)."""
        stat1, move1, stat2, move2 = self.explain(params, None, None, others=False)
        a1, a2 = self.active1, self.active2
        return int(
            min((a1 & (move1 < stat1 - 2 * self.gap)).sum(), (a2 & (move2 < stat2 - 2 * self.gap)).sum())
        )

    # --- motion -----------------------------------------------------------------------------
    def _residuals(self, params: _Params, src1, tgt1, n1, src2, tgt2, n2):
        """Per pair of both directions: the point-to-plane distance, the point distance beyond one
        spacing (a part slid within its own plane overhangs its match's surface at its edges,
        which the plane distance does not see) and a small point-to-point term."""
        fwd = params.motion(self.dphi)
        a = np.concatenate([_move(src1, fwd) - tgt1, _move(src2, _inverse(fwd)) - tgt2])
        n = np.concatenate([n1, n2])
        over = np.maximum(0.0, np.linalg.norm(a, axis=1) - self.gap)
        return np.concatenate([np.einsum("ij,ij->i", a, n), over, np.sqrt(POINT_WEIGHT) * a.ravel()])

    def _prior(self, params: _Params, free_scale: bool) -> np.ndarray:
        """The rate's prior as a residual, in the units of the data's (IRLS with weight 1 on it
        minimises the Cauchy loss plus (rate - 1)² / 2 rate_sigma²); empty without a prior."""
        if not free_scale or self.rate_sigma is None:
            return np.empty(0)
        return np.array([self.sigma * (params.scale - 1.0) / (np.sqrt(2.0) * self.rate_sigma)])

    def _pairs(self, params: _Params, steer1, steer2, part1, part2):
        """Nearest-neighbour pairs: I1's steering points moved forward onto I2's part,
        I2's moved back onto I1's part. The targets are the whole parts, ambiguous points
        included: targets cut off where the steering set ends would pull the sources away from
        the cut (a hinge's side), and bias the pivot."""
        fwd = params.motion(self.dphi)
        src1, src2 = self.c1.points[steer1], self.c2.points[steer2]
        # No hard trimming: a cut by share or by distance drops exactly the far points a wrong
        # axis moves most, which say most about it; the Cauchy weights tame the outliers.
        _, t1 = self.c2.nearest(_move(src1, fwd), part2)
        _, t2 = self.c1.nearest(_move(src2, _inverse(fwd)), part1)
        return src1, self.c2.points[t1], self.c2.normals[t1], src2, self.c1.points[t2], self.c1.normals[t2]

    def _off_hinge(self, params: _Params, steer1, steer2):
        """The steering points that the motion carries three spacings or more (at most half the
        part's largest travel). Near a hinge the labels of both clouds are cut off where their
        explanations tie, and pairs across such cuts pull the pivot towards or away from them."""
        fwd = params.motion(self.dphi)
        out = []
        for c, steer, rt in ((self.c1, steer1, fwd), (self.c2, steer2, _inverse(fwd))):
            travel = np.zeros(len(c.points))
            travel[steer] = np.linalg.norm(_move(c.points[steer], rt) - c.points[steer], axis=1)
            keep = steer & (travel >= min(3 * self.gap, 0.5 * travel.max()))
            out.append(keep if keep.sum() >= 3 else steer)
        return out

    def _cost(self, params: _Params, sets, free_scale: bool) -> tuple[float, tuple]:
        """The robust loss Gauss–Newton lowers (with the rate's prior, if any), with the pairs
        found again for params (returned too: the next step starts from them)."""
        pairs = self._pairs(params, *sets)
        data = cauchy(self._residuals(params, *pairs), self.sigma)
        prior = self._prior(params, free_scale)
        if not prior.size:
            return float(data.mean()), pairs
        return float((data.sum() + (prior**2).sum() / self.sigma**2) / len(data)), pairs

    def gauss_newton(
        self,
        params: _Params,
        steer1,
        steer2,
        part1=None,
        part2=None,
        iters: int = INNER_ITERS,
        free_scale: bool | None = None,
    ) -> _Params:
        """Gauss–Newton (IRLS) on the steering points of both clouds against the other cloud
        (what is left of it to explain, or the given parts); free_scale overrides the fit's."""
        free_scale = self.free_scale if free_scale is None else free_scale
        if steer1.sum() < 3 or steer2.sum() < 3:
            return params
        if params.type == REVOLUTE:  # the band about the hinge: labels there are unsure either way
            steer1, steer2 = self._off_hinge(params, steer1, steer2)
        sets = (
            _at_most(steer1, GN_POINTS),
            _at_most(steer2, GN_POINTS),
            self.active1 if part1 is None else part1,
            self.active2 if part2 is None else part2,
        )
        dof = params.dof(free_scale)
        pairs = self._pairs(params, *sets)
        for _ in range(iters):

            def residuals(p: _Params) -> np.ndarray:
                return np.concatenate([self._residuals(p, *pairs), self._prior(p, free_scale)])

            r0 = residuals(params)
            jac = np.empty((len(r0), dof))
            eps = 1e-6
            for k in range(dof):
                step = np.zeros(dof)
                step[k] = eps
                jac[:, k] = (residuals(params.perturbed(step, free_scale)) - r0) / eps
            w = 1.0 / (1.0 + (r0 / self.sigma) ** 2)  # Cauchy weights (IRLS); the prior's stays 1
            w[len(r0) - len(self._prior(params, free_scale)) :] = 1.0
            h = jac.T @ (w[:, None] * jac)
            g = jac.T @ (w * r0)
            delta = -np.linalg.solve(h + 1e-6 * np.trace(h) / dof * np.eye(dof) + 1e-12 * np.eye(dof), g)
            if not np.isfinite(delta).all():
                break  # a degenerate system: keep the last finite motion
            # Nearest-neighbour pairs make each step short of the optimum (a surface sliding within
            # itself is held only by its edges), so the step is also tried doubled, re-paired.
            before = _move(pairs[0], params.motion(self.dphi))
            tried = [params.perturbed(k * delta, free_scale) for k in (1, 2)]  # ties keep the single step
            costs = [(*self._cost(p, sets, free_scale), p) for p in tried if _finite(p)]
            costs = [c for c in costs if np.isfinite(c[0])]
            if not costs:
                break
            _, pairs, params = min(costs, key=lambda c: c[0])
            if np.abs(_move(pairs[0], params.motion(self.dphi)) - before).max() < 0.01 * self.gap:
                break  # converged: no point moves by a hundredth of a spacing
        return params

    def run(self, params: _Params, mov1: np.ndarray | None = None):
        """EM from params (and I1's movers, if known): (params, mov1, mov2, loss), the loss
        labels-free so that different starts compare."""
        if mov1 is None:
            mov1, mov2, steer1, steer2 = self.label(params, None, None)
        else:
            mov1 = steer1 = mov1 & self.active1
            mov2 = steer2 = self.label(params, mov1, None)[3]
        for _ in range(OUTER_ITERS):  # until the motion stops changing
            if time.monotonic() > self.deadline:
                break
            new = self.gauss_newton(params, steer1, steer2, mov1, mov2)
            mov1, mov2, steer1, steer2 = self.label(new, mov1, mov2)
            change = np.abs(
                _move(self.c1.points[mov1], new.motion(self.dphi))
                - _move(self.c1.points[mov1], params.motion(self.dphi))
            )
            params = new
            if change.size == 0 or change.max() < 0.05 * self.gap:
                break
        mov1, mov2 = self.label(params, mov1, mov2, to_axis=True)[:2]
        loss = self.loss(params)
        return params, mov1, mov2, loss


# ---------------------------------------------------------------------------------------------
# hypotheses and the whole fit
# ---------------------------------------------------------------------------------------------
def _alternatives(g: InitialGuess, points1: np.ndarray) -> list[_Params]:
    """Starts beside the guess: its axis reversed and (when it has a part mask) axes along the
    part's principal directions through its box edges, the few a wrong learned axis or sign needs."""
    out = [_Params(g.type, -g.axis, g.pivot, g.scale)]
    if g.mask is not None and g.mask.sum() >= MIN_PART_POINTS:
        part = points1[g.mask]
        centre = part.mean(0)
        _, _, vt = np.linalg.svd(part - centre, full_matrices=False)
        local = (part - centre) @ vt.T
        lo, hi = local.min(0), local.max(0)
        for k in range(3):
            for sign in (1.0, -1.0):
                axis = sign * vt[k]
                if g.type == PRISMATIC:
                    out.append(_Params(g.type, axis, centre, g.scale))
                    continue
                others = [i for i in range(3) if i != k]
                for ea in (lo[others[0]], hi[others[0]]):
                    for eb in (lo[others[1]], hi[others[1]]):
                        pivot = centre + ea * vt[others[0]] + eb * vt[others[1]]
                        out.append(_Params(g.type, axis, pivot, g.scale))
    return out


def _from_seeds(g: InitialGuess, seeds1: np.ndarray, seeds2: np.ndarray, dphi: float) -> list[_Params]:
    """Starts with the guess's axis (both signs) placed by the seeds, the points of each cloud far
    from the other (what moved away, what moved in): their centroids m1, m2 correspond roughly,
    so a hinge's pivot solves (I - R) c = m2 - R m1 and a slide's direction is m2 - m1. The
    learned axis is good where its pivot and part are not (cabinet doors)."""
    if len(seeds1) < MIN_PART_POINTS // 3 or len(seeds2) < MIN_PART_POINTS // 3:
        return []
    m1, m2 = seeds1.mean(0), seeds2.mean(0)
    if g.type == PRISMATIC:
        d = m2 - m1
        n = np.linalg.norm(d)
        return [] if n == 0 else [_Params(g.type, np.sign(dphi or 1.0) * d / n, m1, g.scale)]
    out = []
    for axis in (g.axis, -g.axis):
        rot = rotation_about(axis, g.scale * dphi)
        out.append(_Params(g.type, axis, hinge_pivot(rot, m2 - rot @ m1, axis), g.scale))
    return out


def fit_articulation(
    points1: np.ndarray,
    pose1,
    points2: np.ndarray,
    pose2,
    guesses: list[InitialGuess],
    free_scale: bool = False,
    time_budget: float | None = None,
    pose_sigma: float = 0.0,
) -> Articulation:
    """Fit every guessed joint between the two frames (see the module docstring).

    guesses: one per moving joint (its index into the pose vectors, its type and a start).
    free_scale: the joints' units are unknown (φ as a fraction of the range, say), so each joint's
    motion per unit of φ is fitted too; otherwise it is 1 and only reported as `rate`.
    Several joints: fitted one after another, the largest |Δφ| first, each on the points the
    earlier ones leave (the later ones explaining points at their guesses); then each once more
    with all the others at their fits, so an early joint gives back what a later one explains.
    time_budget: seconds; past it EM stops with the motion it has (and says so in the notes), and
    the second pass is skipped. pose_sigma: the noise (standard deviation, joint units) of the told
    positions; above 0 each joint's rate is fitted too, under a prior around 1 as wide as the
    noise of |Δφ| allows (√2 pose_sigma / |Δφ|), so the motion follows what the frames show; 0:
    the joints move by exactly Δφ (units known) or their rates are free (free_scale)."""
    pose1, pose2 = np.atleast_1d(np.asarray(pose1, float)), np.atleast_1d(np.asarray(pose2, float))
    c1, c2 = _Cloud(np.asarray(points1, float)), _Cloud(np.asarray(points2, float))
    k1 = _at_most(np.ones(len(points1), bool), SCORE_POINTS)
    k2 = _at_most(np.ones(len(points2), bool), SCORE_POINTS)
    quick_clouds = (_Cloud(c1.points[k1]), _Cloud(c2.points[k2]), k1, k2)  # for the one-shot scores
    order = sorted(guesses, key=lambda g: -abs(pose2[g.joint] - pose1[g.joint]))
    dphi = {g.joint: float(pose2[g.joint] - pose1[g.joint]) for g in order}
    rate_sigma = {
        j: np.sqrt(2.0) * pose_sigma / max(abs(d), 1e-9) if pose_sigma > 0 else None for j, d in dphi.items()
    }
    units_known, free_scale = not free_scale, free_scale or pose_sigma > 0
    fitted: dict[int, tuple] = {}  # joint -> (params, mov1, mov2, loss, fit)
    active1, active2 = np.ones(len(points1), bool), np.ones(len(points2), bool)
    deadline = float("inf") if time_budget is None else time.monotonic() + time_budget
    for n, g in enumerate(order):
        later = [(_Params(o.type, o.axis, o.pivot, o.scale), dphi[o.joint]) for o in order[n + 1 :]]
        fitted[g.joint] = _fit_joint(
            c1,
            c2,
            quick_clouds,
            active1,
            active2,
            g,
            dphi[g.joint],
            later,
            free_scale,
            deadline,
            rate_sigma[g.joint],
        )
        active1, active2 = active1 & ~fitted[g.joint][1], active2 & ~fitted[g.joint][2]
    if len(order) > 1 and time.monotonic() < deadline:
        for g in order:
            others = [(fitted[o.joint][0], dphi[o.joint]) for o in order if o.joint != g.joint]
            rest1 = ~np.any([fitted[o.joint][1] for o in order if o.joint != g.joint], axis=0)
            rest2 = ~np.any([fitted[o.joint][2] for o in order if o.joint != g.joint], axis=0)
            params, mov1 = fitted[g.joint][:2]
            again = InitialGuess(
                g.joint, params.type, params.axis, params.pivot, mov1 if mov1.any() else g.mask, params.scale
            )
            fitted[g.joint] = _fit_joint(
                c1,
                c2,
                None,
                rest1,
                rest2,
                again,
                dphi[g.joint],
                others,
                free_scale,
                deadline,
                rate_sigma[g.joint],
            )
    labels = np.zeros(len(points1), int)
    joints, notes = [], []
    if time.monotonic() > deadline:
        notes.append(f"stopped at the time budget ({time_budget:g} s): the motion is the best found by then")
    for g in order:
        params, mov1, mov2, loss, fit = fitted[g.joint]
        n_part, clear = int(mov1.sum()), fit.clear_movers(params)
        failed = n_part < MIN_PART_POINTS or mov2.sum() < MIN_PART_POINTS or clear < MIN_CLEAR_POINTS
        if not failed:
            rate = params.scale if free_scale else _free_rate(fit, params, mov1, mov2)
        else:
            params, rate = _Params(g.type, g.axis, g.pivot, g.scale), g.scale
            mov1 = np.zeros(len(points1), bool)
            kept = "nothing moving"
            if (
                g.mask is not None
                and g.mask.sum() >= MIN_PART_POINTS
                and fit.clear_movers(params) >= MIN_CLEAR_POINTS // 4
            ):
                mov1, kept = g.mask & (labels == 0), "the initial guess"  # it explains what staying cannot
            notes.append(
                f"joint {g.joint}: the fit failed ({n_part} points on the part, {clear} that only moving "
                f"explains); kept {kept}"
            )
        mov1 = mov1 & (labels == 0)
        part = c1.points[mov1]
        extent = float((part.max(0) - part.min(0)).max()) if len(part) else 0.0
        pivot = params.pivot
        if len(part) and params.type == REVOLUTE:
            pivot = axis_point(params.pivot, params.axis, part.mean(0))
        elif len(part):
            pivot = part.mean(0)
        joints.append(
            JointMotion(
                g.joint,
                params.type,
                params.axis,
                pivot,
                params.scale,
                float(rate),
                float(loss),
                int(mov1.sum()),
                extent,
                failed,
            )
        )
        if pose_sigma > 0 and units_known and not failed:  # the joint moves in its units from φ1 as seen
            joints[-1] = replace(joints[-1], scale=1.0, shift=dphi[g.joint] * (1.0 - params.scale) / 2)
        labels[mov1] = g.joint + 1
    return Articulation(pose1, pose2, joints, labels, notes)


def fallback_articulation(
    pose1, pose2, guesses: list[InitialGuess], n_points: int, reason: str
) -> Articulation:
    """What a fit that failed for an internal reason (`reason`, a word or two) gives: nothing
    moving, each guessed joint kept as its start and marked as a fallback, and a note."""
    joints = [
        JointMotion(
            g.joint,
            g.type,
            g.axis if np.isfinite(g.axis).all() else np.array([0.0, 0, 1]),
            g.pivot if np.isfinite(g.pivot).all() else np.zeros(3),
            fallback=True,
        )
        for g in guesses
    ]
    note = f"the fit failed on this pair ({reason}); nothing is moved"
    return Articulation(np.atleast_1d(pose1), np.atleast_1d(pose2), joints, np.zeros(n_points, int), [note])


def _fit_joint(
    c1: _Cloud,
    c2: _Cloud,
    quick_clouds,
    active1,
    active2,
    g: InitialGuess,
    dphi: float,
    others: list,
    free_scale: bool,
    deadline: float = float("inf"),
    rate_sigma: float | None = None,
):
    """One joint's EM from its guess and (with quick_clouds, the subsampled clouds for one-shot
    scores) the best alternative start: (params, mov1, mov2, loss, fit)."""
    fit = _JointFit(c1, c2, active1, active2, dphi, free_scale, others, deadline, rate_sigma)
    seeds = (
        c1.points[active1 & (fit.static1 > 3 * fit.gap)],
        c2.points[active2 & (fit.static2 > 3 * fit.gap)],
    )
    mask = None if g.mask is None else g.mask & active1
    starts = [_Params(g.type, g.axis, g.pivot, g.scale)]
    if quick_clouds is not None:  # the guess, and the alternatives with the best one-shot scores
        q1, q2, k1, k2 = quick_clouds
        quick = _JointFit(q1, q2, active1[k1], active2[k2], dphi, free_scale, others, rate_sigma=rate_sigma)
        alternatives = _alternatives(g, c1.points) + _from_seeds(g, *seeds, dphi)
        scores = [quick.loss(s) for s in alternatives]
        starts += [alternatives[i] for i in np.argsort(scores)[: HYPOTHESES_REFINED - 1]]
    results = [fit.run(s, mask if k == 0 else None) for k, s in enumerate(starts)]
    # a start whose loss is not finite is dropped (the guess's is kept when every one fails)
    return (*min(results, key=lambda r: r[3] if np.isfinite(r[3]) else np.inf), fit)


def _free_rate(fit: _JointFit, params: _Params, mov1, mov2) -> float:
    """The motion per unit of φ the frames show: the same fit with the scale free, a few steps."""
    return float(fit.gauss_newton(params, mov1, mov2, mov1, mov2, iters=3, free_scale=True).scale)


# ---------------------------------------------------------------------------------------------
# initial guesses
# ---------------------------------------------------------------------------------------------
def guesses_from_decoded_screws(
    points: np.ndarray, screws: np.ndarray, joints: np.ndarray, prismatic: np.ndarray
) -> list[InitialGuess]:
    """Initial guesses from the screw decoder's per-point outputs at `points` (clouds' frame):
    screws (N, J, 9) = rotation rate w, pivot c, slide rate v per unit of φ. The points whose rate
    is large are the part; their sign-aligned mean rate is the axis; their pivots' median, the
    pivot."""
    guesses = []
    for j in joints:
        w, c, v = screws[:, j, :3], screws[:, j, 3:6], screws[:, j, 6:9]
        rates = v if prismatic[j] else w
        mag = np.linalg.norm(rates, axis=1)
        top = np.quantile(mag, 0.95)
        if top <= 1e-9:  # the decoder moves nothing (untrained): no start but the cloud's centre
            guesses.append(
                InitialGuess(
                    int(j), PRISMATIC if prismatic[j] else REVOLUTE, np.array([0.0, 0, 1]), points.mean(0)
                )
            )
            continue
        mask = mag > 0.5 * top
        if mask.sum() < 3:
            mask = mag >= np.quantile(mag, 0.9)
        sel = rates[mask]
        _, _, vt = np.linalg.svd(sel, full_matrices=False)
        d = vt[0] * np.sign(vt[0] @ sel.sum(0) or 1.0)
        axis = d / np.linalg.norm(d)
        scale = float(np.median(mag[mask]))
        if prismatic[j]:
            pivot = points[mask].mean(0)
        else:
            proj = c[mask] - np.outer(c[mask] @ axis, axis)
            pivot = np.median(proj, axis=0)
        guesses.append(
            InitialGuess(int(j), PRISMATIC if prismatic[j] else REVOLUTE, axis, pivot, mask, scale)
        )
    return guesses


def guess_from_rigid(
    joint: int, prismatic: bool, rot: np.ndarray, t: np.ndarray, dphi: float, mask: np.ndarray | None
) -> InitialGuess:
    """An initial guess from a free rigid motion (R, t) from φ1 to φ2 (the screw fit's)."""
    sign = 1.0 if dphi >= 0 else -1.0
    if prismatic:
        n = np.linalg.norm(t)
        axis = sign * t / n if n > 0 else np.array([1.0, 0, 0])
        return InitialGuess(joint, PRISMATIC, axis, np.zeros(3), mask, n / abs(dphi) if n > 0 else 1.0)
    w = Rotation.from_matrix(rot).as_rotvec()
    theta = np.linalg.norm(w)
    if theta < 1e-8:
        return InitialGuess(joint, REVOLUTE, np.array([0, 0, 1.0]), np.zeros(3), mask, 1.0)
    axis = sign * w / theta
    return InitialGuess(joint, REVOLUTE, axis, hinge_pivot(rot, t, axis), mask, theta / abs(dphi))


def with_known_units(guesses: list[InitialGuess]) -> list[InitialGuess]:
    """The guesses with rate 1: the joints' units are what the fit was told."""
    return [replace(g, scale=1.0) for g in guesses]
