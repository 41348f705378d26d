"""The judge of the fits: how well fitted joints explain the pair, which of several fits of a pair
or of a joint wins, and whether a fit failed.

Every judgement is a robust (Cauchy) cost per point of how far points lie off the other cloud's
surface, each point explained by its part's motion or else by staying: the same measure for a
joint's type, a hypothesis of which part moved by which joint, and a learned start against doing
nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partmotion_core.fit.geometry import Cloud, as_cloud, cauchy, staying_cost
from partmotion_core.fit.joint_fit import FittedJoint, Frames
from partmotion_core.fit.joints import MIN_PART_POINTS, REVOLUTE
from partmotion_core.rigid import inverse, move

TIE_MARGIN = 0.03  # a rival fit wins when its pair loss is this much lower
MIN_CLEAR_POINTS = 12  # a motion that explains fewer points than this that staying put cannot is no joint
# a smooth learned field moves static points a little: only clearly worse than staying is doubted
DOUBT_MARGIN = 1.25
# a hinge has two more degrees of freedom than a slide: it is taken over a slide that holds only
# where its loss is this much lower (a rack sliding along its tub's walls ties both ways)
HINGE_MARGIN = 0.05


def pair_loss(frames: Frames, fitted: dict[int, FittedJoint]) -> float:
    """How well the fitted joints explain the whole pair: every point of both clouds is explained
    by its part's motion (a joint that did not fail; the better one where two parts claim it) or
    else by staying, against the whole other cloud; robust (Cauchy) cost per point. A motion counts
    only on its own part: any motion carries some points onto some surface."""
    c1, c2 = frames.c1, frames.c2
    d1 = staying_cost(c1, c2, c2.surface_distance(c1.points))
    d2 = staying_cost(c2, c1, c1.surface_distance(c2.points))
    m1, m2 = np.full(len(d1), np.inf), np.full(len(d2), np.inf)
    for f in fitted.values():
        if failed(f):
            continue
        m1[f.mov1] = np.minimum(m1[f.mov1], c2.surface_distance(move(c1.points[f.mov1], f.motion)))
        m2[f.mov2] = np.minimum(m2[f.mov2], c1.surface_distance(move(c2.points[f.mov2], inverse(f.motion))))
    d1, d2 = np.where(np.isfinite(m1), m1, d1), np.where(np.isfinite(m2), m2, d2)
    sigma = 1.5 * max(c1.gap, c2.gap)
    return float(cauchy(np.concatenate([d1, d2]), sigma).mean())


def clearly_lower(loss: float, than: float) -> bool:
    """Whether a rival fit's pair loss beats another's by more than TIE_MARGIN (near ties keep the
    other); a finite loss beats a NaN one (a fallback's)."""
    return bool(np.isfinite(loss) and not loss >= (1.0 - TIE_MARGIN) * than)


def worse_than_staying(points1: np.ndarray | Cloud, moved1: np.ndarray, points2: np.ndarray | Cloud) -> bool:
    """Whether I1 moved as a prediction says lies on I2 clearly worse (DOUBT_MARGIN) than I1 left
    where it is (robust cost per point, as pair_loss): a motion field that explains the pair
    worse than doing nothing (a learned one on clutter it never saw) is no start to trust."""
    c1, c2 = as_cloud(points1), as_cloud(points2)
    sigma = 1.5 * max(c1.gap, c2.gap)
    stay = lying_on(c2, c1.points, sigma)
    return bool(lying_on(c2, np.asarray(moved1, float), sigma) >= DOUBT_MARGIN * stay)


def lying_on(cloud: Cloud, points: np.ndarray, sigma: float) -> float:
    """How far points lie off a cloud's surface: the robust (Cauchy) cost per point."""
    return float(cauchy(cloud.surface_distance(points), sigma).mean())


def failed(f: FittedJoint) -> bool:
    """Too few points on the part in either cloud, too few that only moving explains, or a hinge
    farther from its part than the part is large (no part turns about an axis it does not touch:
    such a fit flings the part away at other poses)."""
    return (
        f.mov1.sum() < MIN_PART_POINTS
        or f.mov2.sum() < MIN_PART_POINTS
        or f.fit.clear_movers(f.params) < MIN_CLEAR_POINTS
        or hinge_off_part(f)
    )


def hinge_off_part(f: FittedJoint) -> bool:
    if f.params.type != REVOLUTE or not f.mov1.any():
        return False
    part = f.fit.c1.points[f.mov1]
    off = part.mean(0) - f.params.pivot
    off -= f.params.axis * (off @ f.params.axis)
    return bool(np.linalg.norm(off) > (part.max(0) - part.min(0)).max())


@dataclass(frozen=True)
class TypePick:
    """Which of a joint's fits as each type it may be won (its index), and the margin it won by:
    the log of the other's loss over its own (NaN with one fit; below 0 where the better
    explaining fit failed or was a hinge within HINGE_MARGIN of a slide; below TYPE_SURE the type
    is unsure)."""

    best: int
    margin: float


def pick_type(tries: list[FittedJoint]) -> TypePick:
    """Of one joint's fits as each type it may be (one where the type was given), the one that
    explains the pair best: a fit that failed loses to one that did not; where all failed, a hinge
    off its part comes last and the lower loss names the type, not the order they came in; a hinge
    beats a slide that holds only by HINGE_MARGIN (the slide then wins by a negative margin)."""
    # a hinge off its part is a slide's motion passing as a far-off hinge: where every fit
    # failed, the others come first
    score = [(failed(f), hinge_off_part(f), f.loss if np.isfinite(f.loss) else np.inf) for f in tries]
    best = min(range(len(tries)), key=score.__getitem__)
    slides = [k for k, f in enumerate(tries) if f.params.type != REVOLUTE and not score[k][0]]
    if tries[best].params.type == REVOLUTE and slides:
        slide = min(slides, key=score.__getitem__)
        best = slide if score[slide][2] <= (1.0 + HINGE_MARGIN) * score[best][2] else best
    if len(tries) == 1:
        return TypePick(best, float("nan"))
    _, _, own = score[best]
    other = min(loss for k, (_, _, loss) in enumerate(score) if k != best)
    return TypePick(best, float(np.log(max(other, 1e-12) / max(own, 1e-12))))
