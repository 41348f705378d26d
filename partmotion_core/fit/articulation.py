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
until the motion stops changing.

The fit is a pipeline, a module per step:
  * starts (fit/guesses.py): the learned model's decoded screws or the classical axis search's
    motions, and per joint the best alternative beside its guess by a one-shot score;
  * hypotheses of which part moved by which joint (fit/hypotheses.py): the caller's starts, and
    with several joints moving (units known) the starts chosen for all joints together
    (fit/association.py, which also finds which part rides on which) and the caller's given to
    the joints whose magnitudes moved their parts;
  * one joint's fit (fit/joint_fit.py), from each of its starts, the lowest final loss winning;
    several joints one after another, parents first and then the largest |Δφ|, then each once
    more with the others at their fits (here);
  * the judge (fit/judge.py): the hypothesis whose parts explain the pair best wins; a joint whose
    type is not given is fitted both ways and the better explaining fit picks (its margin is
    reported); a fit with too little support fails and its start is kept.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from partmotion_core.fit.geometry import Cloud, as_cloud, axis_point
from partmotion_core.fit.guesses import joint_starts
from partmotion_core.fit.hypotheses import Hypothesis, hypotheses
from partmotion_core.fit.joint_fit import (
    FittedJoint,
    Frames,
    JointFit,
    Other,
    Params,
    fit_joint,
    free_rate,
    on_box_edge,
)
from partmotion_core.fit.joints import MIN_PART_POINTS, REVOLUTE, Articulation, InitialGuess, JointMotion
from partmotion_core.fit.judge import (
    MIN_CLEAR_POINTS,
    clearly_lower,
    failed,
    hinge_off_part,
    pair_loss,
    pick_type,
)
from partmotion_core.rigid import Motion, compose

KEPT_SHARE = 0.5  # of a failed fit's start's part, the most its motion may carry clearly off the other cloud


@dataclass
class JointsFit:
    """A hypothesis fitted: per joint its fit (parents first, then the largest |Δφ|), the start it
    came from and the margin its type won by (judge.pick_type)."""

    fitted: dict[int, FittedJoint]
    chosen: dict[int, InitialGuess]
    margin: dict[int, float]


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
    tried = hypotheses(frames, starts, dphi, units_known)
    fits = [_fit_joints(frames, h, dphi, rate_sigma) for h in tried]
    losses = [pair_loss(frames, f.fitted) for f in fits]
    # near ties go to the earlier hypothesis (the caller's starts first: the learned model's, on
    # the procedural split the better where the losses tie)
    best = 0
    for k in range(1, len(fits)):
        best = k if clearly_lower(losses[k], losses[best]) else best
    won, parent = fits[best], tried[best].parent
    loss = losses[best] if not _on_edges(won) else pair_loss(frames, won.fitted)
    notes = []
    if time.monotonic() > deadline:
        notes.append(f"stopped at the time budget ({time_budget:g} s): the motion is the best found by then")
    labels = np.zeros(len(frames.c1.points), int)
    joints = []
    for j, f in won.fitted.items():  # parents before their children
        jm = replace(
            _result(frames, won.chosen[j], f, labels, notes), type_margin=won.margin[j], parent=parent[j]
        )
        if pose_sigma > 0 and units_known and not jm.fallback:  # moves in its units from φ1 as seen
            jm = replace(jm, scale=1.0, shift=dphi[j] * (1.0 - jm.scale) / 2)
        joints.append(jm)
    return Articulation(pose1, pose2, joints, labels, notes, loss)


def _on_edges(won: JointsFit) -> bool:
    """The answer's hinges held on their parts' edges where they fit there (joint_fit.on_box_edge),
    in place; whether any was."""
    changed = False
    for j, f in won.fitted.items():
        held = on_box_edge(f.fit, f)
        if held is not f and not failed(held):
            won.fitted[j], changed = held, True
    return changed


def _fit_one(
    frames: Frames,
    active1: np.ndarray,
    active2: np.ndarray,
    g: InitialGuess,
    dphi: float,
    others: list[Other],
    rate_sigma: float | None,
    carrier: Motion | None,
    explore: bool,
) -> FittedJoint:
    """One joint's fit on the points still active in each cloud, from its guess and (explore) the
    best alternative start beside it (guesses.joint_starts)."""
    fit = JointFit(
        frames.c1,
        frames.c2,
        active1,
        active2,
        dphi,
        frames.free_scale,
        others,
        frames.deadline,
        rate_sigma,
        carrier,
    )
    starts = joint_starts(frames, fit, g, others, rate_sigma, carrier) if explore else [Params.of(g)]
    return fit_joint(fit, starts, None if g.mask is None else g.mask & active1)


def _second_pass(
    frames: Frames,
    order: list[int],
    fit: JointsFit,
    parent: dict[int, int],
    dphi: dict[int, float],
    rate_sigma: dict[int, float | None],
) -> None:
    """Each joint fitted once more (in place) from its fit, with every other joint at its own: an
    early joint gives back what a later one explains."""
    fitted = fit.fitted
    for j in order:
        rest = [fitted[k] for k in order if k != j]
        f = fitted[j]
        again = InitialGuess(
            j,
            f.params.type,
            f.params.axis,
            f.params.pivot,
            f.mov1 if f.mov1.any() else fit.chosen[j].mask,
            f.params.scale,
        )
        fitted[j] = _fit_one(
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
    frames: Frames, h: Hypothesis, dphi: dict[int, float], rate_sigma: dict[int, float | None]
) -> JointsFit:
    """Every joint fitted from its starts: one after another, parents first and then the largest
    |Δφ|, each on the points the earlier ones leave (the later ones explaining points at their
    starts); then, with several, each once more with all the others at their fits."""
    starts, parent = h.starts, h.parent

    def depth(j: int) -> int:
        return 0 if parent[j] < 0 else 1 + depth(parent[j])

    def start_motion(j: int, g: InitialGuess) -> Motion:  # a joint's part motion at one of its starts
        own = Params.of(g).motion(dphi[j])
        return own if parent[j] < 0 else compose(start_motion(parent[j], starts[parent[j]][0]), own)

    order = sorted(starts, key=lambda j: (depth(j), -abs(dphi[j])))
    out = JointsFit({}, {}, {})
    active1, active2 = np.ones(len(frames.c1.points), bool), np.ones(len(frames.c2.points), bool)
    for n, j in enumerate(order):
        # the joints still to fit explain points anywhere at their starts (their parts are not
        # known yet; a joint of a type not given at both); in the second pass each other joint
        # explains its own fitted part only
        later = [Other(start_motion(k, g)) for k in order[n + 1 :] for g in starts[k]]
        carrier = None if parent[j] < 0 else out.fitted[parent[j]].motion
        tries = [
            _fit_one(frames, active1, active2, g, dphi[j], later, rate_sigma[j], carrier, h.explore)
            for g in starts[j]
        ]
        pick = pick_type(tries)
        out.fitted[j], out.chosen[j], out.margin[j] = tries[pick.best], starts[j][pick.best], pick.margin
        active1, active2 = active1 & ~out.fitted[j].mov1, active2 & ~out.fitted[j].mov2
    if len(order) > 1 and time.monotonic() < frames.deadline:
        _second_pass(frames, order, out, parent, dphi, rate_sigma)
    return out


def _result(
    frames: Frames, g: InitialGuess, f: FittedJoint, labels: np.ndarray, notes: list[str]
) -> JointMotion:
    """The joint as fitted, or its start where the fit failed (too few points on the part, or too
    few that only moving explains), with its part labelled in `labels` (points no earlier joint took)."""
    params, mov1 = f.params, f.mov1
    n_part, clear, fell_back = int(mov1.sum()), f.fit.clear_movers(params), failed(f)
    if not fell_back:
        rate = params.scale if frames.free_scale else free_rate(f)
    else:
        params, rate = Params.of(g), g.scale
        mov1 = np.zeros(len(labels), bool)
        kept = "nothing moving"
        if g.mask is not None and g.mask.sum() >= MIN_PART_POINTS and _start_holds(f, params, g.mask):
            mov1, kept = g.mask & (labels == 0), "the initial guess"  # it explains what staying cannot
        why = "its hinge lies off the part, " if hinge_off_part(f) else ""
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
        fell_back,
    )


def _start_holds(f: FittedJoint, params: Params, mask: np.ndarray) -> bool:
    """A start kept where its fit failed must explain something staying cannot, and must not
    carry most of its own part off the other cloud (a learned part that takes in the wall behind
    a door does; a drawer's walls sliding within their own planes do not)."""
    if f.fit.clear_movers(params) < MIN_CLEAR_POINTS // 4:
        return False
    c = f.fit.explain(params, None, None, others=False)
    part = mask & f.fit.active1
    return int((part & (c.move1 > c.stat1 + 2 * f.fit.gap)).sum()) <= KEPT_SHARE * part.sum()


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
