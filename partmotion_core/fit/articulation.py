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
Several joints are fitted one after another, the largest |Δφ| first, then each once more with the
others at their fits. Initial guesses come from the learned model's decoded screws or the
classical axis search (fit/guesses.py).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from partmotion_core.fit.geometry import Cloud, axis_point
from partmotion_core.fit.joint_fit import FittedJoint, Frames, Params, fit_joint, free_rate
from partmotion_core.fit.joints import MIN_PART_POINTS, REVOLUTE, Articulation, InitialGuess, JointMotion

MIN_CLEAR_POINTS = 12  # a motion that explains fewer points than this that staying put cannot is no joint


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
    deadline = float("inf") if time_budget is None else time.monotonic() + time_budget
    units_known = not free_scale
    frames = Frames(
        Cloud(np.asarray(points1, float)),
        Cloud(np.asarray(points2, float)),
        free_scale or pose_sigma > 0,
        deadline,
    )
    order = sorted(guesses, key=lambda g: -abs(pose2[g.joint] - pose1[g.joint]))
    dphi = {g.joint: float(pose2[g.joint] - pose1[g.joint]) for g in order}
    rate_sigma = {
        j: np.sqrt(2.0) * pose_sigma / max(abs(d), 1e-9) if pose_sigma > 0 else None for j, d in dphi.items()
    }
    fitted: dict[int, FittedJoint] = {}
    active1, active2 = np.ones(len(points1), bool), np.ones(len(points2), bool)
    for n, g in enumerate(order):
        later = [Params.of(o).motion(dphi[o.joint]) for o in order[n + 1 :]]
        fitted[g.joint] = fit_joint(frames, active1, active2, g, dphi[g.joint], later, rate_sigma[g.joint])
        active1, active2 = active1 & ~fitted[g.joint].mov1, active2 & ~fitted[g.joint].mov2
    if len(order) > 1 and time.monotonic() < deadline:
        for g in order:
            rest = [fitted[o.joint] for o in order if o.joint != g.joint]
            f = fitted[g.joint]
            again = InitialGuess(
                g.joint,
                f.params.type,
                f.params.axis,
                f.params.pivot,
                f.mov1 if f.mov1.any() else g.mask,
                f.params.scale,
            )
            fitted[g.joint] = fit_joint(
                frames,
                ~np.any([o.mov1 for o in rest], axis=0),
                ~np.any([o.mov2 for o in rest], axis=0),
                again,
                dphi[g.joint],
                [o.motion for o in rest],
                rate_sigma[g.joint],
                explore=False,
            )
    notes = []
    if time.monotonic() > deadline:
        notes.append(f"stopped at the time budget ({time_budget:g} s): the motion is the best found by then")
    labels = np.zeros(len(points1), int)
    joints = []
    for g in order:
        jm = _result(frames, g, fitted[g.joint], labels, notes)
        if pose_sigma > 0 and units_known and not jm.fallback:  # the joint moves in its units from φ1 as seen
            jm = replace(jm, scale=1.0, shift=dphi[g.joint] * (1.0 - jm.scale) / 2)
        joints.append(jm)
    return Articulation(pose1, pose2, joints, labels, notes)


def _result(
    frames: Frames, g: InitialGuess, f: FittedJoint, labels: np.ndarray, notes: list[str]
) -> JointMotion:
    """The joint as fitted, or its start where the fit failed (too few points on the part, or too
    few that only moving explains), with its part labelled in `labels` (points no earlier joint took)."""
    params, mov1 = f.params, f.mov1
    n_part, clear = int(mov1.sum()), f.fit.clear_movers(params)
    failed = n_part < MIN_PART_POINTS or f.mov2.sum() < MIN_PART_POINTS or clear < MIN_CLEAR_POINTS
    if not failed:
        rate = params.scale if frames.free_scale else free_rate(f)
    else:
        params, rate = Params.of(g), g.scale
        mov1 = np.zeros(len(labels), bool)
        kept = "nothing moving"
        if (
            g.mask is not None
            and g.mask.sum() >= MIN_PART_POINTS
            and f.fit.clear_movers(params) >= MIN_CLEAR_POINTS // 4
        ):
            mov1, kept = g.mask & (labels == 0), "the initial guess"  # it explains what staying cannot
        notes.append(
            f"joint {g.joint}: the fit failed ({n_part} points on the part, {clear} that only moving "
            f"explains); kept {kept}"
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
