"""The articulation fit: per moving joint a motion that obeys what a joint is, and I1's part labels.

A revolute joint turns its part by exactly rate·Δφ about an axis through a pivot, with no slide
along the axis; a prismatic joint slides it by rate·Δφ along a direction. With the joint's units
known (radians, metres) the rate is 1 and only the axis and the pivot are free: 4 degrees of
freedom for a hinge, 2 for a slide, not the 6 of a free rigid fit, whose angle and pitch drift.

Each joint's fit (fit/joint_fit.py) alternates (EM) between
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
Several joints are fitted one after another, parents first and then the largest |Δφ|, then each
once more with the others at their fits; the other joints explain the points of their own parts.
Initial guesses come from the learned model's decoded screws or the classical axis search
(fit/guesses.py). With several joints moving (units known) a second set of starts is chosen for
all joints together (fit/association.py: which part moved by which joint, and which part rides
on which), and where a caller's start's part moved by another joint's magnitude, a third set
gives the starts to the joints whose magnitudes moved them (renamed_by_magnitude); every set is
fitted and the one whose parts explain the pair best wins. A joint whose
type is not given is fitted both ways and the lower loss picks (its margin is reported).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from partmotion_core.fit.association import associate
from partmotion_core.fit.geometry import Cloud, axis_point, cauchy, staying_cost
from partmotion_core.fit.joint_fit import FittedJoint, Frames, JointFit, Other, Params, fit_joint, free_rate
from partmotion_core.fit.joints import MIN_PART_POINTS, REVOLUTE, Articulation, InitialGuess, JointMotion
from partmotion_core.rigid import Motion, compose, inverse, move

TIE_MARGIN = 0.03  # the chosen-together starts win when their fit's pair loss is this much lower
MIN_CLEAR_POINTS = 12  # a motion that explains fewer points than this that staying put cannot is no joint
# a smooth learned field moves static points a little: only clearly worse than staying is doubted
DOUBT_MARGIN = 1.25
RENAME_MARGIN = 0.2  # a start goes to a joint whose magnitude explains its part this much better
KEPT_SHARE = 0.5  # of a failed fit's start's part, the most its motion may carry clearly off the other cloud


def fit_articulation(
    points1: np.ndarray | Cloud,
    pose1,
    points2: np.ndarray | Cloud,
    pose2,
    guesses: list[InitialGuess],
    free_scale: bool = False,
    time_budget: float | None = None,
    pose_sigma: float = 0.0,
) -> Articulation:
    """Fit every guessed joint between the two frames (see the module docstring).

    points1, points2: the clouds, or their Cloud (built once where a caller judges the pair too).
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
    deadline = float("inf") if time_budget is None else time.monotonic() + time_budget
    units_known = not free_scale
    frames = Frames(as_cloud(points1), as_cloud(points2), free_scale or pose_sigma > 0, deadline)
    starts: dict[int, list[InitialGuess]] = {}  # per joint its guesses, one per type it may be
    for g in guesses:
        starts.setdefault(g.joint, []).append(g)
    dphi = {j: float(pose2[j] - pose1[j]) for j in starts}
    rate_sigma = {
        j: np.sqrt(2.0) * pose_sigma / max(abs(d), 1e-9) if pose_sigma > 0 else None for j, d in dphi.items()
    }
    hypotheses = _hypotheses(frames, starts, dphi, units_known)
    fits = [_fit_joints(frames, h, p, dphi, rate_sigma, explore) for h, p, explore in hypotheses]
    losses = [_pair_loss(frames, f[0]) for f in fits]
    # near ties go to the earlier hypothesis (the caller's starts first: the learned model's, on
    # the procedural split the better where the losses tie)
    best = 0
    for k in range(1, len(fits)):
        best = k if clearly_lower(losses[k], losses[best]) else best
    (fitted, chosen, margin), parent = fits[best], hypotheses[best][1]
    notes = []
    if time.monotonic() > deadline:
        notes.append(f"stopped at the time budget ({time_budget:g} s): the motion is the best found by then")
    labels = np.zeros(len(frames.c1.points), int)
    joints = []
    for j in fitted:  # parents before their children
        jm = replace(
            _result(frames, chosen[j], fitted[j], labels, notes), type_margin=margin[j], parent=parent[j]
        )
        if pose_sigma > 0 and units_known and not jm.fallback:  # moves in its units from φ1 as seen
            jm = replace(jm, scale=1.0, shift=dphi[j] * (1.0 - jm.scale) / 2)
        joints.append(jm)
    return Articulation(pose1, pose2, joints, labels, notes, losses[best])


def _hypotheses(
    frames: Frames, starts: dict[int, list[InitialGuess]], dphi: dict[int, float], units_known: bool
):
    """The hypotheses of which part moved by which joint, as (starts, parents, explore): the
    caller's starts, and with several joints moving (units known: each joint's magnitude names its
    part) the ones chosen together (each a search's best already: no alternatives beside them) and
    the caller's renamed by magnitude; each is fitted in full and the one that explains the pair
    best wins."""
    hypotheses = [(starts, {j: -1 for j in starts}, True)]
    if len(starts) > 1 and units_known:
        hypotheses.append((*associate(frames.c1, frames.c2, dphi, starts), False))
        renamed = renamed_by_magnitude(frames, starts, dphi)
        if renamed is not None:
            hypotheses.append((renamed, {j: -1 for j in starts}, True))
    return hypotheses


def renamed_by_magnitude(
    frames: Frames, starts: dict[int, list[InitialGuess]], dphi: dict[int, float]
) -> dict[int, list[InitialGuess]] | None:
    """The caller's starts given to the joints whose magnitudes their parts moved by, where that
    is not the joint they came with: each start's part is fitted (its axis and pivot, a few
    Gauss–Newton steps) at the |Δφ| of every joint of its type, and the joints take the starts
    whose parts their magnitudes explain best (an assignment; a start moves only where another
    joint's magnitude explains its part clearly better than its own joint's). A learned start
    names a part by its joint badly where several moved; the magnitude names it. None: every
    start is best at its own joint's."""
    own = [j for j, gs in starts.items() if len(gs) == 1 and gs[0].mask is not None]
    own = [j for j in own if starts[j][0].mask.sum() >= MIN_PART_POINTS and abs(dphi[j]) > 1e-9]
    if len(own) < 2:
        return None
    c1, c2 = frames.c1, frames.c2
    ones1, ones2 = np.ones(len(c1.points), bool), np.ones(len(c2.points), bool)
    sigma = 1.5 * max(c1.gap, c2.gap)
    cost, fitted = np.full((len(own), len(own)), np.inf), {}
    for b, j in enumerate(own):
        fit = JointFit(c1, c2, ones1, ones2, dphi[j], False)
        for a, k in enumerate(own):
            g = starts[k][0]
            if g.type != starts[j][0].type:
                continue
            # the start's motion turned the way it turns its part, by joint j's magnitude
            start = Params(g.type, np.sign(dphi[k]) * np.sign(dphi[j]) * g.axis, g.pivot, 1.0)
            mov2 = fit.label(start, g.mask, None)[3]
            p = fit.gauss_newton(start, g.mask, mov2, g.mask, mov2)
            moved = move(c1.points[g.mask], p.motion(dphi[j]))
            cost[a, b], fitted[a, b] = _lying_on(c2, moved, sigma), p
    rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e9))
    better = cost < (1.0 - RENAME_MARGIN) * np.diag(cost)[:, None]
    renamed = [(a, b) for a, b in zip(rows, cols) if b != a and better[a, b]]
    if not renamed:
        return None
    out = dict(starts)
    for a, b in renamed:
        p = fitted[a, b]
        out[own[b]] = [InitialGuess(own[b], p.type, p.axis, p.pivot, starts[own[a]][0].mask)]
    return out


def _second_pass(
    frames: Frames,
    order: list[int],
    fitted: dict[int, FittedJoint],
    chosen: dict[int, InitialGuess],
    parent: dict[int, int],
    dphi: dict[int, float],
    rate_sigma: dict[int, float | None],
) -> None:
    """Each joint fitted once more (in place) from its fit, with every other joint at its own: an
    early joint gives back what a later one explains."""
    for j in order:
        rest = [fitted[k] for k in order if k != j]
        f = fitted[j]
        again = InitialGuess(
            j,
            f.params.type,
            f.params.axis,
            f.params.pivot,
            f.mov1 if f.mov1.any() else chosen[j].mask,
            f.params.scale,
        )
        fitted[j] = fit_joint(
            frames,
            ~np.any([o.mov1 for o in rest], axis=0),
            ~np.any([o.mov2 for o in rest], axis=0),
            again,
            dphi[j],
            [Other(o.motion, o.mov1, o.mov2) for o in rest],
            rate_sigma[j],
            None if parent[j] < 0 else fitted[parent[j]].motion,
            explore=False,
        )


def _fit_joints(
    frames: Frames,
    starts: dict[int, list[InitialGuess]],
    parent: dict[int, int],
    dphi: dict[int, float],
    rate_sigma: dict[int, float | None],
    explore: bool = True,
) -> tuple[dict[int, FittedJoint], dict[int, InitialGuess], dict[int, float]]:
    """Every joint fitted from its starts: one after another, parents first and then the largest
    |Δφ|, each on the points the earlier ones leave (the later ones explaining points at their
    starts); then, with several, each once more with all the others at their fits. Returns the
    fits (in that order), the start each came from and the type margins (_pick_type)."""

    def depth(j: int) -> int:
        return 0 if parent[j] < 0 else 1 + depth(parent[j])

    def start_motions(j: int) -> list[Motion]:  # a joint's part motion at each of its starts
        own = [Params.of(g).motion(dphi[j]) for g in starts[j]]
        if parent[j] < 0:
            return own
        carried = start_motions(parent[j])[0]  # its parent's, at the parent's first start
        return [compose(carried, m) for m in own]

    order = sorted(starts, key=lambda j: (depth(j), -abs(dphi[j])))
    fitted: dict[int, FittedJoint] = {}
    chosen: dict[int, InitialGuess] = {}
    margin: dict[int, float] = {}
    active1, active2 = np.ones(len(frames.c1.points), bool), np.ones(len(frames.c2.points), bool)
    for n, j in enumerate(order):
        # the joints still to fit explain points anywhere at their starts (their parts are not
        # known yet; a joint of a type not given at both); in the second pass each other joint
        # explains its own fitted part only
        later = [Other(m) for k in order[n + 1 :] for m in start_motions(k)]
        carrier = None if parent[j] < 0 else fitted[parent[j]].motion
        tries = [
            fit_joint(frames, active1, active2, g, dphi[j], later, rate_sigma[j], carrier, explore)
            for g in starts[j]
        ]
        best, margin[j] = _pick_type(tries)
        fitted[j], chosen[j] = tries[best], starts[j][best]
        active1, active2 = active1 & ~fitted[j].mov1, active2 & ~fitted[j].mov2
    if len(order) > 1 and time.monotonic() < frames.deadline:
        _second_pass(frames, order, fitted, chosen, parent, dphi, rate_sigma)
    return fitted, chosen, margin


def _pair_loss(frames: Frames, fitted: dict[int, FittedJoint]) -> float:
    """How well the fitted joints explain the whole pair: every point of both clouds is explained
    by its part's motion (a joint that did not fail; the better one where two parts claim it) or
    else by staying, against the whole other cloud; robust (Cauchy) cost per point. A motion counts
    only on its own part: any motion carries some points onto some surface."""
    c1, c2 = frames.c1, frames.c2
    d1 = staying_cost(c1, c2, c2.surface_distance(c1.points)[0])
    d2 = staying_cost(c2, c1, c1.surface_distance(c2.points)[0])
    m1, m2 = np.full(len(d1), np.inf), np.full(len(d2), np.inf)
    for f in fitted.values():
        if _failed(f):
            continue
        m1[f.mov1] = np.minimum(m1[f.mov1], c2.surface_distance(move(c1.points[f.mov1], f.motion))[0])
        m2[f.mov2] = np.minimum(
            m2[f.mov2], c1.surface_distance(move(c2.points[f.mov2], inverse(f.motion)))[0]
        )
    d1, d2 = np.where(np.isfinite(m1), m1, d1), np.where(np.isfinite(m2), m2, d2)
    sigma = 1.5 * max(c1.gap, c2.gap)
    return float(cauchy(np.concatenate([d1, d2]), sigma).mean())


def clearly_lower(loss: float, than: float) -> bool:
    """Whether a rival fit's pair loss beats another's by more than TIE_MARGIN (near ties keep the
    other); a finite loss beats a NaN one (a fallback's)."""
    return bool(np.isfinite(loss) and not loss >= (1.0 - TIE_MARGIN) * than)


def as_cloud(points: np.ndarray | Cloud) -> Cloud:
    return points if isinstance(points, Cloud) else Cloud(np.asarray(points, float))


def worse_than_staying(points1: np.ndarray | Cloud, moved1: np.ndarray, points2: np.ndarray | Cloud) -> bool:
    """Whether I1 moved as a prediction says lies on I2 clearly worse (DOUBT_MARGIN) than I1 left
    where it is (robust cost per point, as _pair_loss): a motion field that explains the pair
    worse than doing nothing (a learned one on clutter it never saw) is no start to trust."""
    c1, c2 = as_cloud(points1), as_cloud(points2)
    sigma = 1.5 * max(c1.gap, c2.gap)
    stay = _lying_on(c2, c1.points, sigma)
    return bool(_lying_on(c2, np.asarray(moved1, float), sigma) >= DOUBT_MARGIN * stay)


def _lying_on(cloud: Cloud, points: np.ndarray, sigma: float) -> float:
    """How far points lie off a cloud's surface: the robust (Cauchy) cost per point."""
    return float(cauchy(cloud.surface_distance(points)[0], sigma).mean())


def _failed(f: FittedJoint) -> bool:
    """Too few points on the part in either cloud, too few that only moving explains, or a hinge
    farther from its part than the part is large (no part turns about an axis it does not touch:
    such a fit flings the part away at other poses)."""
    return (
        f.mov1.sum() < MIN_PART_POINTS
        or f.mov2.sum() < MIN_PART_POINTS
        or f.fit.clear_movers(f.params) < MIN_CLEAR_POINTS
        or _hinge_off_part(f)
    )


def _hinge_off_part(f: FittedJoint) -> bool:
    if f.params.type != REVOLUTE or not f.mov1.any():
        return False
    part = f.fit.c1.points[f.mov1]
    off = part.mean(0) - f.params.pivot
    off -= f.params.axis * (off @ f.params.axis)
    return bool(np.linalg.norm(off) > (part.max(0) - part.min(0)).max())


def _pick_type(tries: list[FittedJoint]) -> tuple[int, float]:
    """Of one joint's fits as each type it may be (one where the type was given), the index of
    the one that explains the pair best (a fit that failed loses to one that did not; where all
    failed, a hinge off its part comes last and the lower loss names the type, not the order they
    came in), and the margin it won by: the log of the other's loss over its own (NaN with one fit;
    below 0 where the better explaining fit failed; below TYPE_SURE the type is unsure)."""
    # a hinge off its part is a slide's motion passing as a far-off hinge: where every fit
    # failed, the others come first
    score = [(_failed(f), _hinge_off_part(f), f.loss if np.isfinite(f.loss) else np.inf) for f in tries]
    best = min(range(len(tries)), key=score.__getitem__)
    if len(tries) == 1:
        return best, float("nan")
    other = min(score[k][2] for k in range(len(tries)) if k != best)
    return best, float(np.log(max(other, 1e-12) / max(score[best][2], 1e-12)))


def _result(
    frames: Frames, g: InitialGuess, f: FittedJoint, labels: np.ndarray, notes: list[str]
) -> JointMotion:
    """The joint as fitted, or its start where the fit failed (too few points on the part, or too
    few that only moving explains), with its part labelled in `labels` (points no earlier joint took)."""
    params, mov1 = f.params, f.mov1
    n_part, clear, failed = int(mov1.sum()), f.fit.clear_movers(params), _failed(f)
    if not failed:
        rate = params.scale if frames.free_scale else free_rate(f)
    else:
        params, rate = Params.of(g), g.scale
        mov1 = np.zeros(len(labels), bool)
        kept = "nothing moving"
        if g.mask is not None and g.mask.sum() >= MIN_PART_POINTS and _start_holds(f, params, g.mask):
            mov1, kept = g.mask & (labels == 0), "the initial guess"  # it explains what staying cannot
        why = "its hinge lies off the part, " if _hinge_off_part(f) else ""
        notes.append(
            f"joint {g.joint}: the fit failed ({why}{n_part} points on the part, {clear} that only "
            f"moving explains); kept {kept}"
        )
    mov1 = mov1 & (labels == 0)
    part = frames.c1.points[mov1]
    extent = float((part.max(0) - part.min(0)).max()) if len(part) else 0.0
    pivot = params.pivot
    if len(part) and params.type == REVOLUTE:
        pivot = axis_point(params.pivot, params.axis, part.mean(0))
    elif len(part):
        pivot = part.mean(0)
    labels[mov1] = g.joint + 1
    return JointMotion(
        g.joint,
        params.type,
        params.axis,
        pivot,
        params.scale,
        float(rate),
        float(f.loss),
        int(mov1.sum()),
        extent,
        failed,
    )


def _start_holds(f: FittedJoint, params: Params, mask: np.ndarray) -> bool:
    """A start kept where its fit failed must explain something staying cannot, and must not
    carry most of its own part off the other cloud (a learned part that takes in the wall behind
    a door does; a drawer's walls sliding within their own planes do not)."""
    if f.fit.clear_movers(params) < MIN_CLEAR_POINTS // 4:
        return False
    stay, moved, _, _ = f.fit.explain(params, None, None, others=False)
    part = mask & f.fit.active1
    return int((part & (moved > stay + 2 * f.fit.gap)).sum()) <= KEPT_SHARE * part.sum()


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
