"""The hypotheses of which part moved by which joint: the caller's starts, and with several joints
moving (units known: each joint's magnitude names its part) the starts chosen together
(fit/association.py) and the caller's renamed by magnitude. Each is fitted in full and the judge
(fit/judge.py) keeps the one that explains the pair best."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from partmotion_core.fit.association import associate
from partmotion_core.fit.joint_fit import Frames, JointFit, Params
from partmotion_core.fit.joints import MIN_PART_POINTS, InitialGuess
from partmotion_core.fit.judge import lying_on
from partmotion_core.rigid import move

RENAME_MARGIN = 0.2  # a start goes to a joint whose magnitude explains its part this much better


@dataclass
class Hypothesis:
    """Per joint its starts (one per type it may be), the joint whose part carries it (-1: the
    static body), and whether its joints' fits explore alternatives beside their starts (the starts
    chosen together are each a search's best already)."""

    starts: dict[int, list[InitialGuess]]
    parent: dict[int, int]
    explore: bool = True


def hypotheses(
    frames: Frames, starts: dict[int, list[InitialGuess]], dphi: dict[int, float], units_known: bool
) -> list[Hypothesis]:
    """The caller's starts first, then (several joints, units known) the ones chosen together and
    the caller's renamed by magnitude, where there are such."""
    out = [Hypothesis(starts, {j: -1 for j in starts})]
    if len(starts) > 1 and units_known:
        together = associate(frames.c1, frames.c2, dphi, starts)
        out.append(Hypothesis(together.starts, together.parent, explore=False))
        renamed = renamed_by_magnitude(frames, starts, dphi)
        if renamed is not None:
            out.append(Hypothesis(renamed, {j: -1 for j in starts}))
    return out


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
            mov2 = fit.label(start, g.mask, None).steer2
            p = fit.gauss_newton(start, g.mask, mov2, g.mask, mov2)
            moved = move(c1.points[g.mask], p.motion(dphi[j]))
            cost[a, b], fitted[a, b] = lying_on(c2, moved, sigma), p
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
