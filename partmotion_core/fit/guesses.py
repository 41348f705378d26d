"""Where a joint's fit starts: the learned model's decoded screws (`guesses_from_decoded_screws`),
the classical axis search's rigid motions (`guess_from_rigid`), and the few alternatives beside a
guess that a wrong learned axis, sign or pivot needs (`alternatives`, `from_seeds`), of which the
best by a one-shot score is refined beside the guess (`joint_starts`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from partmotion_core.fit.geometry import hinge_pivot
from partmotion_core.fit.joint_fit import STARTS_REFINED, Frames, JointFit, Other, Params
from partmotion_core.fit.joints import MIN_PART_POINTS, PRISMATIC, REVOLUTE, InitialGuess
from partmotion_core.rigid import Motion, rotation_about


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


def alternatives(g: InitialGuess, points1: np.ndarray) -> list[InitialGuess]:
    """Starts beside the guess: its axis reversed and (when it has a part mask) axes along the
    part's principal directions through its box edges, the few a wrong learned axis or sign needs."""
    out = [InitialGuess(g.joint, g.type, -g.axis, g.pivot, scale=g.scale)]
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
                    out.append(InitialGuess(g.joint, g.type, axis, centre, scale=g.scale))
                    continue
                others = [i for i in range(3) if i != k]
                for ea in (lo[others[0]], hi[others[0]]):
                    for eb in (lo[others[1]], hi[others[1]]):
                        pivot = centre + ea * vt[others[0]] + eb * vt[others[1]]
                        out.append(InitialGuess(g.joint, g.type, axis, pivot, scale=g.scale))
    return out


def from_seeds(g: InitialGuess, seeds1: np.ndarray, seeds2: np.ndarray, dphi: float) -> list[InitialGuess]:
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
        return (
            [] if n == 0 else [InitialGuess(g.joint, g.type, np.sign(dphi or 1.0) * d / n, m1, scale=g.scale)]
        )
    out = []
    for axis in (g.axis, -g.axis):
        rot = rotation_about(axis, g.scale * dphi)
        out.append(InitialGuess(g.joint, g.type, axis, hinge_pivot(rot, m2 - rot @ m1, axis), scale=g.scale))
    return out


def joint_starts(
    frames: Frames,
    fit: JointFit,
    g: InitialGuess,
    others: list[Other] = (),
    rate_sigma: float | None = None,
    carrier: Motion | None = None,
) -> list[Params]:
    """The starts one joint's fit refines: its guess and the best of the alternatives beside it
    (alternatives, from_seeds) by a one-shot loss on the pair's subsampled clouds, on the points
    still active in each cloud (fit's)."""
    k1, k2 = frames.k1, frames.k2
    seeds = (
        frames.c1.points[fit.active1 & (fit.static1 > 3 * fit.gap)],
        frames.c2.points[fit.active2 & (fit.static2 > 3 * fit.gap)],
    )
    quick = JointFit(
        frames.q1,
        frames.q2,
        fit.active1[k1],
        fit.active2[k2],
        fit.dphi,
        frames.free_scale,
        [o.subset(k1, k2) for o in others],
        rate_sigma=rate_sigma,
        carrier=carrier,
    )
    options = [Params.of(a) for a in alternatives(g, frames.c1.points) + from_seeds(g, *seeds, fit.dphi)]
    scores = quick.losses(options) if options else []
    return [Params.of(g)] + [options[i] for i in np.argsort(scores)[: STARTS_REFINED - 1]]
