"""Which part moved by which joint, when several joints move between the two frames.

Every moving part leaves seeds: points of I1 that staying put cannot explain (far from I2), and
points of I2 far from I1. A joint's motion is known up to its axis and pivot (units known: a hinge
turns by exactly Δφ, a slide by exactly Δφ), so candidate motions for every joint are searched on
small chunks of I1's seeds (axis directions on a sphere, the pivot placed so that the chunk lands
where I2's seeds are), beside the starts the caller has (the learned model's). A candidate's
support is the seeds it explains in both clouds (moved forwards from I1 or backwards from I2 they
land on the other cloud), the fewer of the two. Joints then take candidates greedily, the best
supported first, each taking its seeds from the rest: a joint's magnitude names its part, and two
joints cannot explain the same points. A joint whose part rides on one already taken (a handle on
a door) is searched again with that part's motion as a carrier. Each joint's chosen candidate is
the start of its EM fit (fit/articulation.py).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from partmotion_core.data.articulated import rotation_about
from partmotion_core.fit.geometry import Cloud, Motion, compose, hinge_pivot, inverse, move
from partmotion_core.fit.joints import PRISMATIC, InitialGuess
from partmotion_core.fit.screw_fit import fibonacci_directions
from partmotion_core.metrics import kabsch

SEED_SPACINGS = 3.0  # a seed lies this many point spacings from the other cloud
LAND_SPACINGS = 2.0  # a seed moved within this many spacings of the other cloud is explained
MIN_SUPPORT = 12  # seeds a candidate must explain in each cloud to name a part
CHUNK_POINTS = 16  # seeds of a chunk the direction search scores
HINGE_DIRECTIONS, SLIDE_DIRECTIONS = 96, 256  # axis directions searched per chunk
KEPT = 2  # candidates kept per chunk, joint and type
CLAIM_COST = 0.3  # what a seed costs a joint where the learned model gives it to another
PER_JOINT = 8  # candidates per joint the joint choice weighs
BEAM = 64  # partial choices the joint choice keeps
NORMAL_AGREEMENT = np.cos(np.radians(20.0))  # |cos| of the angle between a moved normal and its match


@dataclass
class Candidate:
    """A joint's motion as one hypothesis: its start for the fit, its motion from I1 to I2 (its
    carrier's included) and the joint whose part carries it (-1: the static body)."""

    guess: InitialGuess
    motion: Motion
    parent: int = -1


def associate(
    c1: Cloud, c2: Cloud, dphi: dict[int, float], starts: dict[int, list[InitialGuess]]
) -> tuple[dict[int, list[InitialGuess]], dict[int, int]]:
    """Starts for every moving joint chosen together (the module docstring), and each joint's
    parent (-1: the static body). starts: per joint the caller's guesses, one per type it may be;
    a joint no candidate supports keeps the caller's."""
    gap = max(c1.gap, c2.gap)
    stay1, stay2 = c2.tree.query(c1.points)[0], c1.tree.query(c2.points)[0]
    seeds1, seeds2 = stay1 > SEED_SPACINGS * gap, stay2 > SEED_SPACINGS * gap
    if seeds1.sum() < MIN_SUPPORT or seeds2.sum() < MIN_SUPPORT:
        return starts, {j: -1 for j in starts}
    # where a moved part can land: the other cloud's points off this one (a part moved onto the
    # static body, which both clouds show, explains nothing)
    off1, off2 = stay1 > LAND_SPACINGS * gap, stay2 > LAND_SPACINGS * gap
    seeds = _Seeds(c1, c2, seeds1, seeds2, (_Land(c1, off1), _Land(c2, off2)), gap, _claims(starts, seeds1))
    n_chunks = min(4 * len(starts) + 2, 24)
    chunks1 = _chunks(c1.points, seeds1, n_chunks)
    landing = [c2.points[k].mean(0) for k in _chunks(c2.points, seeds2, n_chunks)]
    options: dict[int, list[Candidate]] = {}
    for j, gs in starts.items():
        found = [Candidate(g, _motion(g, dphi[j])) for g in gs]
        for g in gs:
            for chunk in chunks1:
                found += _search(
                    c1.points[chunk], c1.normals[chunk], seeds.lands[1], landing, g, dphi[j], gap
                )
        options[j] = _best(found, seeds, dphi[j], PER_JOINT)
    picks = _select(options, seeds, sorted(starts, key=lambda j: -abs(dphi[j])))
    # a joint left without a part of its own may ride on a part chosen: search it carried by each
    for j in [j for j in starts if picks.get(j) is None]:
        unexplained = seeds.explained(picks.values()) > 0.5
        carried = [
            c
            for p in picks.values()
            if p is not None
            for c in _carried(p, seeds, unexplained, starts[j], dphi[j], off2)
        ]
        gains = [float(np.minimum(seeds.explained(picks.values()), seeds.cost(c)).sum()) for c in carried]
        before = float(seeds.explained(picks.values()).sum())
        if carried and before - min(gains) >= MIN_SUPPORT:
            picks[j] = carried[int(np.argmin(gains))]
    owner = seeds.owner(picks)
    out = {}
    for j, gs in starts.items():
        c = picks.get(j)
        if c is None:
            out[j] = gs
            continue
        mask = np.zeros(len(c1.points), bool)
        mask[np.flatnonzero(seeds1)[owner[: seeds1.sum()] == j]] = True
        # a joint of a type not given is still fitted both ways: the caller's other-type start stays
        out[j] = [replace(c.guess, mask=mask)] + [g for g in gs if g.type != c.guess.type]
    return out, {j: picks[j].parent if picks.get(j) is not None else -1 for j in starts}


class _Seeds:
    """The seeds of both clouds and what a candidate's motion leaves unexplained of them: per
    seed a cost in 0 (it lands on the other cloud's landing points) to 1 (it does not)."""

    def __init__(
        self, c1: Cloud, c2: Cloud, seeds1, seeds2, lands, gap: float, claims: dict[int, np.ndarray]
    ):
        self.c1, self.c2, self.lands, self.gap = c1, c2, lands, gap
        # per joint, I1's seeds its start's part claims for another joint and not for it: a seed
        # this joint explains costs CLAIM_COST there (two joints turned by nearly the same angle
        # explain each other's parts about equally; the learned model's parts then decide)
        self.claimed_by_others = claims
        self.p1, self.n1 = c1.points[seeds1], c1.normals[seeds1]
        self.p2, self.n2 = c2.points[seeds2], c2.normals[seeds2]
        self._costs: dict[int, np.ndarray] = {}

    def cost(self, c: Candidate) -> np.ndarray:
        if id(c) not in self._costs:
            rot, _ = c.motion
            back = inverse(c.motion)
            d = np.concatenate(
                [
                    self.lands[1].distance(move(self.p1, c.motion), self.n1 @ rot.T),
                    self.lands[0].distance(move(self.p2, back), self.n2 @ back[0].T),
                ]
            )
            cost = np.minimum(1.0, (d / (LAND_SPACINGS * self.gap)) ** 2)
            other = self.claimed_by_others.get(c.guess.joint)
            if other is not None:
                cost[: len(self.p1)] = np.where(
                    other, np.maximum(cost[: len(self.p1)], CLAIM_COST), cost[: len(self.p1)]
                )
            self._costs[id(c)] = cost
        return self._costs[id(c)]

    def explained(self, picks) -> np.ndarray:
        """Per seed the lowest cost of the picks (1 where no pick explains it)."""
        out = np.ones(len(self.p1) + len(self.p2))
        for c in picks:
            if c is not None:
                out = np.minimum(out, self.cost(c))
        return out

    def owner(self, picks: dict[int, Candidate | None]) -> np.ndarray:
        """Per seed the joint of the pick that explains it best (-1: none explains it)."""
        joints = [j for j, c in picks.items() if c is not None]
        if not joints:
            return np.full(len(self.p1) + len(self.p2), -1)
        costs = np.stack([self.cost(picks[j]) for j in joints])
        best = costs.argmin(0)
        return np.where(costs.min(0) < 0.5, np.array(joints)[best], -1)


def _claims(starts: dict[int, list[InitialGuess]], seeds1: np.ndarray) -> dict[int, np.ndarray]:
    """Per joint whose start has a part: I1's seeds that another joint's start claims and its own
    does not (_Seeds)."""
    masks = {j: gs[0].mask[seeds1] for j, gs in starts.items() if gs[0].mask is not None}
    out = {}
    for j, own in masks.items():
        others = [m for k, m in masks.items() if k != j]
        if others:
            out[j] = np.any(others, axis=0) & ~own
    return out


def _best(found: list[Candidate], seeds: _Seeds, dphi: float, n: int) -> list[Candidate]:
    """The n candidates that explain the most seeds alone, of those whose hinge touches its part."""
    gain = [float((1.0 - seeds.cost(c)).sum()) if _hinge_on_part(c, seeds, dphi) else 0.0 for c in found]
    return [found[k] for k in np.argsort(gain)[::-1][:n] if gain[k] > 0]


def _hinge_on_part(c: Candidate, seeds: _Seeds, dphi: float) -> bool:
    """A hinge's axis runs along its part's edge or through it (a door, a lid, a blade): the part's
    seeds nearest the axis lie about where a point starts to move a seed's distance, not farther.
    A candidate that carries one panel onto another's place about a far axis fails this."""
    if c.guess.type == PRISMATIC or c.parent >= 0:
        return True
    part = seeds.p1[seeds.cost(c)[: len(seeds.p1)] < 0.5]
    if not len(part):
        return False
    axis, pivot = c.guess.axis, c.guess.pivot
    off = part - pivot
    r = np.linalg.norm(off - np.outer(off @ axis, axis), axis=1).min()
    return bool(r <= (SEED_SPACINGS + 3.0) * seeds.gap / max(abs(dphi * c.guess.scale), 1e-3))


def _select(
    options: dict[int, list[Candidate]], seeds: _Seeds, order: list[int]
) -> dict[int, Candidate | None]:
    """One candidate per joint (or none) that together leave the fewest seeds unexplained: a beam
    search over the joints in `order`, BEAM partial choices kept at each step."""
    start = np.ones(len(seeds.p1) + len(seeds.p2))
    beam: list[tuple[float, np.ndarray, dict]] = [(float(start.sum()), start, {})]
    for j in order:
        grown = []
        for _, left, picks in beam:
            grown.append((float(left.sum()), left, picks | {j: None}))
            for c in options[j]:
                after = np.minimum(left, seeds.cost(c))
                if left.sum() - after.sum() >= MIN_SUPPORT:  # a part must explain seeds of its own
                    grown.append((float(after.sum()), after, picks | {j: c}))
        grown.sort(key=lambda b: b[0])
        beam = grown[:BEAM]
    return beam[0][2]


def _motion(g: InitialGuess, dphi: float) -> Motion:
    amount = g.scale * dphi
    if g.type == PRISMATIC:
        return np.eye(3), amount * g.axis
    rot = rotation_about(g.axis, amount)
    return rot, g.pivot - rot @ g.pivot


def _chunks(points: np.ndarray, mask: np.ndarray, n: int) -> list[np.ndarray]:
    """The masked points cut into at most n compact chunks (farthest-point centres, each point to
    its nearest), as index arrays; chunks of fewer than CHUNK_POINTS / 2 points are dropped."""
    idx = np.flatnonzero(mask)
    centres = [idx[0]]
    d = np.linalg.norm(points[idx] - points[idx[0]], axis=1)
    for _ in range(min(n, len(idx)) - 1):
        centres.append(idx[int(np.argmax(d))])
        d = np.minimum(d, np.linalg.norm(points[idx] - points[centres[-1]], axis=1))
    owner = cKDTree(points[centres]).query(points[idx])[1]
    return [idx[owner == k] for k in range(len(centres)) if (owner == k).sum() >= CHUNK_POINTS // 2]


def _search(
    chunk: np.ndarray,
    normals: np.ndarray,
    land: _Land,
    landing: list[np.ndarray],
    g: InitialGuess,
    dphi: float,
    gap: float,
) -> list[Candidate]:
    """The KEPT motions of joint g's type and magnitude that carry the chunk best onto the target
    tree: hinges about HINGE_DIRECTIONS axes, each placed so that the chunk's centre lands on one of
    the landing points (the other cloud's seed chunks), or slides along SLIDE_DIRECTIONS; each then
    polished on the whole chunk (_polish)."""
    pick = np.linspace(0, len(chunk) - 1, min(CHUNK_POINTS, len(chunk))).astype(int)
    sub, sub_normals = chunk[pick], normals[pick]
    m1 = chunk.mean(0)
    amount = g.scale * dphi
    if g.type == PRISMATIC:
        axes = fibonacci_directions(SLIDE_DIRECTIONS)
        rots, ts = np.repeat(np.eye(3)[None], len(axes), axis=0), amount * axes
    else:
        dirs = fibonacci_directions(HINGE_DIRECTIONS)
        axes, rots, ts = [], [], []
        for u in dirs:
            rot = rotation_about(u, amount)
            for m2 in landing:
                c = hinge_pivot(rot, m2 - rot @ m1, u)
                axes.append(u), rots.append(rot), ts.append(c - rot @ c)
        axes, rots, ts = np.array(axes), np.array(rots), np.array(ts)
    moved = np.einsum("mij,nj->mni", rots, sub) + ts[:, None]
    turned = np.einsum("mij,nj->mni", rots, sub_normals)
    d = land.distance(moved.reshape(-1, 3), turned.reshape(-1, 3)).reshape(len(axes), -1)
    d = np.minimum(d, 3 * LAND_SPACINGS * gap)  # a point with no match costs the same, however far
    score = np.sort(d, axis=1)[:, : max(1, int(0.8 * d.shape[1]))].mean(1)
    out = []
    for k in np.argsort(score)[:KEPT]:
        axis, rot, t = _polish(chunk, land.tree, g.type, amount, axes[k], rots[k], ts[k], gap)
        pivot = m1 if g.type == PRISMATIC else hinge_pivot(rot, t, axis)
        out.append(Candidate(InitialGuess(g.joint, g.type, axis, pivot, None, g.scale), (rot, t)))
    return out


def _polish(chunk, target: cKDTree, type: str, amount: float, axis, rot, t, gap: float, iters: int = 5):
    """A few trimmed ICP steps of the chunk onto the target from (rot, t), each put back onto the
    joint's kind of motion by its magnitude: a turn by exactly `amount` about the fitted rotation's
    axis through its pivot, or a slide of exactly `amount` along the fitted shift."""
    for _ in range(iters):
        d, j = target.query(chunk @ rot.T + t)
        keep = d <= max(np.quantile(d, 0.8), gap)
        if keep.sum() < 4:
            break
        if type == PRISMATIC:
            shift = t + (target.data[j[keep]] - (chunk[keep] + t)).mean(0)
            n = np.linalg.norm(shift)
            if n == 0:
                break
            axis = np.sign(amount or 1.0) * shift / n
            t = amount * axis
            continue
        r_free, t_free = kabsch(chunk[keep], target.data[j[keep]])
        w = Rotation.from_matrix(r_free).as_rotvec()
        if np.linalg.norm(w) < 1e-9:
            break
        axis = np.sign(amount or 1.0) * w / np.linalg.norm(w)
        rot = rotation_about(axis, amount)
        c = hinge_pivot(rot, t_free, axis)
        t = c - rot @ c
    return axis, rot, t


class _Land:
    """Where a moved part can land in one cloud: its points off the other cloud (a part moved onto
    the static body, which both clouds show, explains nothing), with their normals."""

    def __init__(self, cloud: Cloud, off: np.ndarray, carried: Motion | None = None):
        points, normals = cloud.points[off], cloud.normals[off]
        if carried is not None:  # the landing points taken back by a parent part's motion
            points, normals = move(points, carried), normals @ carried[0].T
        self.points, self.normals, self.tree = points, normals, cKDTree(points)

    def distance(self, x: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Distance of x to the nearest landing point; infinite where the surfaces' normals
        disagree by more than NORMAL_AGREEMENT (one flat panel moved onto another's plane at an
        angle is not that panel)."""
        d, j = self.tree.query(x)
        agree = np.abs(np.einsum("ij,ij->i", normals, self.normals[j])) >= NORMAL_AGREEMENT
        return np.where(agree, d, np.inf)


def _support(c: Candidate, c1: Cloud, c2: Cloud, lands, free1, free2, gap: float):
    """(seeds of I1, seeds of I2) among the free ones that the candidate's motion carries onto
    the other cloud's landing points (lands: I1's and I2's)."""
    ex1, ex2 = np.zeros(len(free1), bool), np.zeros(len(free2), bool)
    rot, t = c.motion
    if free1.any():
        moved = move(c1.points[free1], c.motion)
        ex1[free1] = lands[1].distance(moved, c1.normals[free1] @ rot.T) < LAND_SPACINGS * gap
    if free2.any():
        back = inverse(c.motion)
        moved = move(c2.points[free2], back)
        ex2[free2] = lands[0].distance(moved, c2.normals[free2] @ back[0].T) < LAND_SPACINGS * gap
    return ex1, ex2


def _carried(pick: Candidate, seeds: _Seeds, unexplained, gs, dphi: float, off2) -> list[Candidate]:
    """Candidates for a joint (its starts gs) as a child of the part `pick`: its own motion searched
    against I2's landing points taken back by the part's motion, on the seeds still unexplained."""
    c1, c2 = seeds.c1, seeds.c2
    n1 = len(seeds.p1)
    free1 = np.zeros(len(c1.points), bool)
    free1[np.flatnonzero(c2.tree.query(c1.points)[0] > SEED_SPACINGS * seeds.gap)[unexplained[:n1]]] = True
    if free1.sum() < MIN_SUPPORT:
        return []
    land = _Land(c2, off2, inverse(pick.motion))
    landing = [land.points.mean(0)] + [
        move(c2.points[k], inverse(pick.motion)).mean(0) for k in _chunks(c2.points, off2, 6)
    ]
    out = []
    for g in gs:
        for chunk in _chunks(c1.points, free1, 6):
            for own in _search(c1.points[chunk], c1.normals[chunk], land, landing, g, dphi, seeds.gap):
                out.append(Candidate(own.guess, compose(pick.motion, own.motion), pick.guess.joint))
    return out
