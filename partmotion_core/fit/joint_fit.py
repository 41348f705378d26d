"""The EM fit of one joint between two frames: labels of both clouds and Gauss–Newton on the
joint's parameters, alternated until the motion stops changing (one step of the pipeline of
fit/articulation.py).

A joint whose part rides on another's (a handle on a door) is fitted with its parent's motion
between the frames as a carrier: the part moves by carrier ∘ own, and only its own is free.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from partmotion_core.fit.geometry import Cloud, at_most, box_axes, cauchy, flood, staying_cost, tangent_basis
from partmotion_core.fit.joints import REVOLUTE, InitialGuess, JointMotion
from partmotion_core.rigid import Motion, compose, inverse, move

POINT_WEIGHT = 0.1  # share of the point-to-point term beside the point-to-plane one
OUTER_ITERS, INNER_ITERS = 12, 6  # EM rounds; Gauss–Newton steps per round
GN_POINTS = 400  # steering points per direction a Gauss–Newton step uses (4 or 2 unknowns)
SCORE_POINTS = 512  # points per cloud the one-shot scores of the starts use
STARTS_REFINED = 2  # starts refined in full: the guess and the best other by a one-shot score
# The starts' EMs are independent and spend most of their time in tree queries and numpy, which
# release the GIL: they run side by side on the cores (one pool for the process, its threads kept).
_STARTS = ThreadPoolExecutor(STARTS_REFINED, thread_name_prefix="partmotion-fit")
# With the rate free, a Gauss–Newton step on a nearly flat rate direction can be huge and exp() of
# it overflow: a step changes the log-rate by at most RATE_STEP, and the rate stays in RATE_LIMITS.
RATE_STEP = 1.0
RATE_LIMITS = (1e-4, 1e4)
EDGE_MAX_DEG = 30.0  # on_box_edge: a hinge this near one of its part's box edges is tried on it
EDGE_MARGIN = 0.03  # and held there where its loss is at most this much higher
MIN_BOX_POINTS = 24  # a part's box needs this many points
NEAR_OUTLINE = 0.25  # on_box_outline: outline points within this share of the box's width of the hinge
ONE_SIDED_SHARE = 0.1  # clear_movers: the least share of one cloud's count the other must show


@dataclass
class Params:
    type: str
    axis: np.ndarray
    pivot: np.ndarray
    scale: float
    axis_held: bool = False  # the axis stays where it is (a hinge on its part's edge): pivot only

    def perturbed(self, p: np.ndarray, free_scale: bool) -> Params:
        """A step p in the tangent space: 2 for the axis (unless held), 2 for the pivot (hinge), 1
        for the scale."""
        e1, e2 = tangent_basis(self.axis)
        axis, k = self.axis, 0
        if not self.axis_held:
            axis = self.axis + p[0] * e1 + p[1] * e2
            axis, k = axis / np.linalg.norm(axis), 2
        pivot = self.pivot
        if self.type == REVOLUTE:
            pivot = self.pivot + p[k] * e1 + p[k + 1] * e2
            k += 2
        scale = self.scale
        if free_scale:
            scale = float(np.clip(scale * np.exp(np.clip(p[k], -RATE_STEP, RATE_STEP)), *RATE_LIMITS))
        return Params(self.type, axis, pivot, scale, self.axis_held)

    def dof(self, free_scale: bool) -> int:
        return (0 if self.axis_held else 2) + (2 if self.type == REVOLUTE else 0) + int(free_scale)

    def motion(self, dphi: float) -> Motion:
        return JointMotion(0, self.type, self.axis, self.pivot, self.scale).transform(dphi)

    @classmethod
    def of(cls, g: InitialGuess) -> Params:
        return cls(g.type, g.axis, g.pivot, g.scale)


def finite(params: Params) -> bool:
    return bool(
        np.isfinite(params.axis).all() and np.isfinite(params.pivot).all() and np.isfinite(params.scale)
    )


@dataclass
class Costs:
    """Every point's cost of each explanation: static (staying, or another joint's motion) and
    moving by this joint, for I1 (stat1, move1) and I2 (stat2, move2)."""

    stat1: np.ndarray
    move1: np.ndarray
    stat2: np.ndarray
    move2: np.ndarray


@dataclass
class Labels:
    """One EM round's labels: the moving part in each cloud, and of it the points that steer the
    motion (the clear movers and what only moving can explain)."""

    mov1: np.ndarray
    mov2: np.ndarray
    steer1: np.ndarray
    steer2: np.ndarray


@dataclass
class Pairs:
    """Nearest-neighbour pairs of a Gauss–Newton step: I1's steering points (src1) with their
    matches on I2's part (tgt1, normals n1), and I2's with theirs on I1's."""

    src1: np.ndarray
    tgt1: np.ndarray
    n1: np.ndarray
    src2: np.ndarray
    tgt2: np.ndarray
    n2: np.ndarray


@dataclass
class Step:
    """A Gauss–Newton iterate: its parameters, its robust loss, the pairs found again for it and
    their residuals (the rate's prior included), from which the next step starts."""

    params: Params
    loss: float
    pairs: Pairs
    residuals: np.ndarray


class JointFit:
    """EM over the labels of both clouds and Gauss–Newton over one joint's parameters."""

    def __init__(
        self,
        c1: Cloud,
        c2: Cloud,
        active1: np.ndarray,
        active2: np.ndarray,
        dphi: float,
        free_scale: bool,
        others: list[Other] = (),
        deadline: float = float("inf"),
        rate_sigma: float | None = None,
        carrier: Motion | None = None,
    ):
        self.c1, self.c2, self.dphi, self.free_scale = c1, c2, dphi, free_scale
        self.carrier = carrier  # the parent part's motion between the frames (None: the static body)
        # the rate's prior, N(1, rate_sigma²), from the told poses' noise; None: no prior (the
        # rate is fixed at 1, or, with free_scale, free)
        self.rate_sigma = rate_sigma
        self.deadline = deadline  # time.monotonic() past which EM stops with what it has
        self.active1, self.active2 = active1, active2  # points not yet explained by another joint
        self.gap = max(c1.gap, c2.gap)
        self.sigma = 1.5 * self.gap  # Cauchy scale: a point spacing and a half
        # The other joints' parts (at their fits or starts) explain their points too: without them
        # a second door that moved would look like this joint's part (static cannot explain it).
        # Only on their parts: a door turned by nearly the same angle on the same hinge line
        # explains this door's points as well, and would take them from it.
        # Staying put is measured against the whole other cloud (what is left to explain), so a
        # part's labels in one cloud cannot make the other's static points look moving (a hinge
        # post next to a door leaf); it does not depend on the motion, so it is measured once.
        # the distance itself for the count of what only moving explains (a drawer's front hidden
        # behind itself pulled out is still explained by its motion alone); the cost for the rest
        self.off1 = c2.surface_distance(c1.points, active2)
        self.off2 = c1.surface_distance(c2.points, active1)
        self.stay1, self.stay2 = staying_cost(c1, c2, self.off1), staying_cost(c2, c1, self.off2)
        other1, other2 = np.full(len(c1.points), np.inf), np.full(len(c2.points), np.inf)
        for o in others:  # what staying explains better needs no exact other distance (cap)
            p1 = np.ones(len(c1.points), bool) if o.part1 is None else o.part1
            p2 = np.ones(len(c2.points), bool) if o.part2 is None else o.part2
            other1[p1] = np.minimum(
                other1[p1],
                c2.surface_distance(move(c1.points[p1], o.motion), active2, self.stay1[p1]),
            )
            other2[p2] = np.minimum(
                other2[p2],
                c1.surface_distance(move(c2.points[p2], inverse(o.motion)), active1, self.stay2[p2]),
            )
        self.static1, self.static2 = np.minimum(self.stay1, other1), np.minimum(self.stay2, other2)

    def forward(self, params: Params) -> Motion:
        """The part's motion from I1 to I2 under params: its own, carried by its parent's."""
        own = params.motion(self.dphi)
        return own if self.carrier is None else compose(self.carrier, own)

    # --- labels ------------------------------------------------------------------------------
    def explain(
        self, params: Params, mov1: np.ndarray | None, mov2: np.ndarray | None, others: bool = True
    ) -> Costs:
        """Static and moving costs of every point of both clouds, against the other cloud's parts
        (the whole other cloud where no labels are known yet); "static" includes being explained
        by a joint still to fit (others=False: staying alone, by the distance, hidden points too).
        A moving cost more than two spacings above the static one may be inf (a bounded search)."""
        fwd = self.forward(params)
        m2 = self.active2 if mov2 is None else self.active2 & mov2
        m1 = self.active1 if mov1 is None else self.active1 & mov1
        stat1, stat2 = (self.static1, self.static2) if others else (self.off1, self.off2)
        # a moving cost two spacings above the static one decides nothing (_resolve, clear_movers
        # and articulation._start_holds compare them a spacing or two apart): it may come back inf
        move1 = self.c2.surface_distance(move(self.c1.points, fwd), m2, stat1 + 2 * self.gap)
        move2 = self.c1.surface_distance(move(self.c2.points, inverse(fwd)), m1, stat2 + 2 * self.gap)
        return Costs(stat1, move1, stat2, move2)

    def label(self, params: Params, mov1, mov2, to_axis: bool = False) -> Labels:
        """The moving part in each cloud and its steering points. Only the clear movers
        steer the motion: the ambiguous ones are explained as well by staying, so they say little
        about it, and a hinge post taken in by the extent rule would pull the axis towards it.
        to_axis: a hinged part's extent reaches its axis (for the final labels only: during EM it
        let the static posts beside a door's hinge steer, 1.1° -> 2.8° off on a test door)."""
        c = self.explain(params, mov1, mov2)
        fwd = self.forward(params)
        x2_in_1 = move(self.c2.points, inverse(fwd))  # I2 in the part's frame at φ1
        hinge = params if to_axis and params.type == REVOLUTE else None
        new1, clear1 = self._resolve(
            c.stat1, c.move1, self.c1.points, self.active1, self.c1.points, x2_in_1, c.stat2, c.move2, hinge
        )
        new2, clear2 = self._resolve(
            c.stat2, c.move2, x2_in_1, self.active2, self.c2.points, self.c1.points, c.stat1, c.move1, hinge
        )
        return Labels(new1, new2, clear1, clear2)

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
        lo, hi = np.percentile(local, [1, 99], axis=0) + [[-0.5 * self.gap], [0.5 * self.gap]]
        if hinge is not None:
            foot = (hinge.pivot + np.outer((part - hinge.pivot) @ hinge.axis, hinge.axis) - centre) @ vt[:2].T
            foot_lo, foot_hi = np.percentile(foot, [1, 99], axis=0)
            lo[:2], hi[:2] = np.minimum(lo[:2], foot_lo), np.maximum(hi[:2], foot_hi)
        cand_local = (x_part_frame - centre) @ vt.T
        inside = np.all((cand_local >= lo) & (cand_local <= hi), axis=1)
        moving = flood(x_own, clear, (ambiguous & inside) | unexplained, 3 * self.gap)
        return moving, clear | (moving & unexplained)

    # --- loss -------------------------------------------------------------------------------
    def loss(self, params: Params) -> float:
        """Robust cost per point of both clouds, each point taking its better explanation against
        the whole other cloud: free of the labels, so hypotheses with different parts compare."""
        (loss,) = self.losses([params])
        return loss

    def losses(self, options: list[Params]) -> list[float]:
        """loss of each of several params, their tree queries made as one per cloud."""
        fwd = [self.forward(p) for p in options]
        x1, x2 = self.c1.points, self.c2.points
        # each point takes the lesser of its costs: a moving one above the static decides nothing
        move1 = self.c2.surface_distance(
            np.concatenate([move(x1, f) for f in fwd]), self.active2, np.tile(self.static1, len(fwd))
        )
        move2 = self.c1.surface_distance(
            np.concatenate([move(x2, inverse(f)) for f in fwd]), self.active1, np.tile(self.static2, len(fwd))
        )
        a1, a2 = self.active1, self.active2
        out = []
        for m1, m2 in zip(move1.reshape(len(options), -1), move2.reshape(len(options), -1)):
            d = np.concatenate([np.minimum(self.static1, m1)[a1], np.minimum(self.static2, m2)[a2]])
            out.append(float(cauchy(d, self.sigma).mean()))
        return out

    def clear_movers(self, params: Params) -> int:
        """Points that only the motion explains (staying put leaves them two spacings farther from
        the other cloud): a motion that explains none is no joint, however low its loss (the better
        of two explanations is never worse than staying). Counted in the cloud that shows more of
        them where the other shows a few (ONE_SIDED_SHARE of as many): a drawer nested in its
        cabinet at φ1 lies near the cabinet's surfaces, and only pulled out does it show its motion."""
        c = self.explain(params, None, None, others=False)
        n1 = int((self.active1 & (c.move1 < c.stat1 - 2 * self.gap)).sum())
        n2 = int((self.active2 & (c.move2 < c.stat2 - 2 * self.gap)).sum())
        return max(n1, n2) if min(n1, n2) >= ONE_SIDED_SHARE * max(n1, n2) else min(n1, n2)

    # --- motion -----------------------------------------------------------------------------
    def _residuals(self, params: Params, pairs: Pairs) -> np.ndarray:
        """Per pair of both directions: the point-to-plane distance, the point distance beyond one
        spacing (a part slid within its own plane overhangs its match's surface at its edges,
        which the plane distance does not see) and a small point-to-point term."""
        fwd, q = self.forward(params), pairs
        a = np.concatenate([move(q.src1, fwd) - q.tgt1, move(q.src2, inverse(fwd)) - q.tgt2])
        n = np.concatenate([q.n1, q.n2])
        over = np.maximum(0.0, np.linalg.norm(a, axis=1) - self.gap)
        return np.concatenate([np.einsum("ij,ij->i", a, n), over, np.sqrt(POINT_WEIGHT) * a.ravel()])

    def _prior(self, params: Params, free_scale: bool) -> np.ndarray:
        """The rate's prior as a residual, in the units of the data's (IRLS with weight 1 on it
        minimises the Cauchy loss plus (rate - 1)² / 2 rate_sigma²); empty without a prior."""
        if not free_scale or self.rate_sigma is None:
            return np.empty(0)
        return np.array([self.sigma * (params.scale - 1.0) / (np.sqrt(2.0) * self.rate_sigma)])

    def _pairs(self, params: Params, steer1, steer2, part1, part2) -> Pairs:
        """Nearest-neighbour pairs: I1's steering points moved forward onto I2's part,
        I2's moved back onto I1's part. The targets are the whole parts, ambiguous points
        included: targets cut off where the steering set ends would pull the sources away from
        the cut (a hinge's side), and bias the pivot."""
        fwd = self.forward(params)
        src1, src2 = self.c1.points[steer1], self.c2.points[steer2]
        # No hard trimming: a cut by share or by distance drops exactly the far points a wrong
        # axis moves most, which say most about it; the Cauchy weights tame the outliers.
        _, t1 = self.c2.nearest(move(src1, fwd), part2)
        _, t2 = self.c1.nearest(move(src2, inverse(fwd)), part1)
        return Pairs(
            src1, self.c2.points[t1], self.c2.normals[t1], src2, self.c1.points[t2], self.c1.normals[t2]
        )

    def _off_hinge(self, params: Params, steer1, steer2):
        """The steering points that the motion carries three spacings or more (at most half the
        part's largest travel). Near a hinge the labels of both clouds are cut off where their
        explanations tie, and pairs across such cuts pull the pivot towards or away from them."""
        fwd = self.forward(params)
        out = []
        for c, steer, rt in ((self.c1, steer1, fwd), (self.c2, steer2, inverse(fwd))):
            travel = np.zeros(len(c.points))
            travel[steer] = np.linalg.norm(move(c.points[steer], rt) - c.points[steer], axis=1)
            keep = steer & (travel >= min(3 * self.gap, 0.5 * travel.max()))
            out.append(keep if keep.sum() >= 3 else steer)
        return out

    def _step(self, params: Params, sets, free_scale: bool) -> Step:
        """params as a Gauss–Newton iterate: the robust loss Gauss–Newton lowers (with the rate's
        prior, if any), the pairs found again for params and their residuals, prior included."""
        pairs = self._pairs(params, *sets)
        data, prior = self._residuals(params, pairs), self._prior(params, free_scale)
        loss = cauchy(data, self.sigma)
        if not prior.size:
            return Step(params, float(loss.mean()), pairs, data)
        total = (loss.sum() + (prior**2).sum() / self.sigma**2) / len(loss)
        return Step(params, float(total), pairs, np.concatenate([data, prior]))

    def gauss_newton(
        self,
        params: Params,
        steer1,
        steer2,
        part1=None,
        part2=None,
        iters: int = INNER_ITERS,
        free_scale: bool | None = None,
    ) -> Params:
        """Gauss–Newton (IRLS) on the steering points of both clouds against the other cloud
        (what is left of it to explain, or the given parts); free_scale overrides the fit's."""
        free_scale = self.free_scale if free_scale is None else free_scale
        if steer1.sum() < 3 or steer2.sum() < 3:
            return params
        if params.type == REVOLUTE:  # the band about the hinge: labels there are unsure either way
            steer1, steer2 = self._off_hinge(params, steer1, steer2)
        sets = (
            at_most(steer1, GN_POINTS),
            at_most(steer2, GN_POINTS),
            self.active1 if part1 is None else part1,
            self.active2 if part2 is None else part2,
        )
        dof = params.dof(free_scale)
        at = self._step(params, sets, free_scale)
        for _ in range(iters):
            params, pairs, r0 = at.params, at.pairs, at.residuals

            def residuals(p: Params) -> np.ndarray:
                return np.concatenate([self._residuals(p, pairs), self._prior(p, free_scale)])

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
            before = move(pairs.src1, self.forward(params))
            tried = [params.perturbed(k * delta, free_scale) for k in (1, 2)]  # ties keep the single step
            steps = [self._step(p, sets, free_scale) for p in tried if finite(p)]
            steps = [s for s in steps if np.isfinite(s.loss)]
            if not steps:
                break
            at = min(steps, key=lambda s: s.loss)
            if np.abs(move(at.pairs.src1, self.forward(at.params)) - before).max() < 0.01 * self.gap:
                break  # converged: no point moves by a hundredth of a spacing
        return at.params

    def run(self, params: Params, mov1: np.ndarray | None = None) -> FittedJoint:
        """EM from params (and I1's movers, if known); the loss labels-free so that different
        starts compare."""
        if mov1 is None:
            lab = self.label(params, None, None)
        else:
            mov1 = mov1 & self.active1
            steer2 = self.label(params, mov1, None).steer2
            lab = Labels(mov1, steer2, mov1, steer2)
        for _ in range(OUTER_ITERS):  # until the motion stops changing
            if time.monotonic() > self.deadline:
                break
            new = self.gauss_newton(params, lab.steer1, lab.steer2, lab.mov1, lab.mov2)
            lab = self.label(new, lab.mov1, lab.mov2)
            change = np.abs(
                move(self.c1.points[lab.mov1], self.forward(new))
                - move(self.c1.points[lab.mov1], self.forward(params))
            )
            params = new
            if change.size == 0 or change.max() < 0.05 * self.gap:
                break
        final = self.label(params, lab.mov1, lab.mov2, to_axis=True)
        return FittedJoint(params, final.mov1, final.mov2, self.loss(params), self)


@dataclass
class Other:
    """Another joint as one joint's fit sees it: its part's motion from I1 to I2 and its part in
    each cloud (None: anywhere, where its part is not known yet)."""

    motion: Motion
    part1: np.ndarray | None = None
    part2: np.ndarray | None = None

    def subset(self, k1: np.ndarray, k2: np.ndarray) -> Other:
        """The same on the clouds' subsets k1, k2 (boolean masks)."""
        return Other(
            self.motion,
            None if self.part1 is None else self.part1[k1],
            None if self.part2 is None else self.part2[k2],
        )


@dataclass
class Frames:
    """The pair as the fits of its joints share it: both clouds, their subsamples for the starts'
    one-shot scores (with the masks that chose them), whether the rates are free, and the deadline
    (time.monotonic()) past which EM stops with what it has."""

    c1: Cloud
    c2: Cloud
    free_scale: bool
    deadline: float = float("inf")

    def __post_init__(self):
        self.k1 = at_most(np.ones(len(self.c1.points), bool), SCORE_POINTS)
        self.k2 = at_most(np.ones(len(self.c2.points), bool), SCORE_POINTS)
        self.q1 = Cloud(self.c1.points[self.k1], self.c1.viewpoint)
        self.q2 = Cloud(self.c2.points[self.k2], self.c2.viewpoint)


@dataclass
class FittedJoint:
    """One joint's fit: its parameters, its part in each cloud, its labels-free loss and the fit
    that made it (for its motion and its counts)."""

    params: Params
    mov1: np.ndarray
    mov2: np.ndarray
    loss: float
    fit: JointFit

    @property
    def motion(self) -> Motion:
        """The part's motion from I1 to I2 (its parent's included)."""
        return self.fit.forward(self.params)


def fit_joint(fit: JointFit, starts: list[Params], mask1: np.ndarray | None = None) -> FittedJoint:
    """EM from each start (the first with I1's movers mask1, where known), side by side; the lowest
    final loss wins (a start whose loss is not finite is dropped; the first is kept when every one
    fails)."""
    results = list(_STARTS.map(fit.run, starts, [mask1] + [None] * (len(starts) - 1)))
    return min(results, key=lambda r: r.loss if np.isfinite(r.loss) else np.inf)


def on_box_edge(fit: JointFit, fitted: FittedJoint) -> FittedJoint:
    """A hinge fitted near one of its part's box edges (box_axes), fitted again with its axis held
    there, wins where it explains the pair about as well (EDGE_MARGIN): furniture hinges run along
    their panels' edges (within 0.5° on the real objects' true parts), and a small part turned a
    little explains the pair about as well with its axis some degrees off, which extrapolated
    to other poses is centimetres. Then the hinge through the box's outline near it (on_box_outline)."""
    f = fitted
    if f.params.type != REVOLUTE or f.mov1.sum() < MIN_BOX_POINTS or not np.isfinite(f.loss):
        return f
    part = fit.c1.points[f.mov1]
    edges = box_axes(part)
    cos = edges @ f.params.axis
    k = int(np.argmax(np.abs(cos)))
    if abs(cos[k]) < np.cos(np.radians(EDGE_MAX_DEG)):
        return f
    axis = np.sign(cos[k]) * edges[k]
    if abs(cos[k]) <= np.cos(np.radians(0.1)):
        again = fit.run(Params(REVOLUTE, axis, f.params.pivot, f.params.scale, axis_held=True), f.mov1)
        f = again if np.isfinite(again.loss) and again.loss <= (1.0 + EDGE_MARGIN) * f.loss else f
    return on_box_outline(fit, f, part, axis, np.delete(edges, k, axis=0))


def on_box_outline(
    fit: JointFit, f: FittedJoint, part: np.ndarray, axis: np.ndarray, across: np.ndarray
) -> FittedJoint:
    """The hinge along axis through a corner or side midpoint of its part's box (the box's other
    two edges, across) near the fit's hinge (NEAR_OUTLINE), the best as it stands or refitted from
    there with the pivot free, where that explains the pair better than the fit: a door's hinge
    lies on its leaf's edge, and EM, steered by the clear movers only, can carry the pivot
    centimetres in front of the leaf to a loss higher than the edge's. Only near: a door turned a
    little can explain the pair better turned about its far edge."""
    c = part.mean(0)
    span = (part - c) @ across.T
    at = [(s.min(), (s.min() + s.max()) / 2, s.max()) for s in span.T]
    outline = np.array([(at[0][i], at[1][j]) for i in range(3) for j in range(3) if (i, j) != (1, 1)])
    line = f.params.pivot + f.params.axis * ((c - f.params.pivot) @ f.params.axis)  # the fit's, by c
    off = np.linalg.norm(outline - (line - c) @ across.T, axis=1)
    near = outline[off <= max(NEAR_OUTLINE * np.ptp(span, axis=0).max(), off.min())]
    edges = [
        Params(REVOLUTE, axis, c + u * across[0] + v * across[1], f.params.scale, axis_held=True)
        for u, v in near
    ]
    losses = fit.losses(edges)
    k = int(np.argmin(losses))
    again = fit.run(edges[k], f.mov1)  # from the edge, the pivot free: the true line may lie near it
    own, on_edge, refit = (x if np.isfinite(x) else np.inf for x in (f.loss, losses[k], again.loss))
    if own <= min(on_edge, refit):  # ties keep the fit, then the edge as it stands
        return f
    if refit < on_edge:
        return again
    final = fit.label(edges[k], f.mov1, f.mov2, to_axis=True)  # labelled only where it wins
    return FittedJoint(edges[k], final.mov1, final.mov2, float(losses[k]), fit)


def free_rate(fitted: FittedJoint) -> float:
    """The motion per unit of φ the frames show: the same fit with the scale free, a few steps."""
    f = fitted
    return float(f.fit.gauss_newton(f.params, f.mov1, f.mov2, f.mov1, f.mov2, iters=3, free_scale=True).scale)
