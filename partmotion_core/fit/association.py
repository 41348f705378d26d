"""Which part moved by which joint, when several joints move between the two frames.

Every moving part leaves seeds: points of I1 that staying put cannot explain (far from I2), and
points of I2 far from I1. A joint's motion is known up to its axis and pivot (units known: a hinge
turns by exactly Δφ, a slide by exactly Δφ), so candidate motions for every joint are searched on
small chunks of I1's seeds (axis directions on a sphere, the pivot placed so that the chunk lands
where I2's seeds are), beside the starts the caller has (the learned model's), and the best are
refined by the fit's Gauss–Newton. A candidate explains a seed that it carries onto the other
cloud's points off the first. A beam search over the joints then picks one candidate per joint
(or none) that together leave the fewest seeds unexplained, with a cost for each boundary two
picks draw through seeds they explain clearly (one rigid part is one motion): a joint's magnitude
names its part, and two joints cannot explain the same points. A joint left without a part (a
handle on a door) is searched again with each chosen part's motion as a carrier. Each joint's
chosen candidate is the start of its EM fit (fit/articulation.py).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from partmotion_core.fit.geometry import Cloud, flood, hinge_pivot, hinge_pivots, voted_pivots
from partmotion_core.fit.joint_fit import JointFit, Params, finite
from partmotion_core.fit.joints import PRISMATIC, InitialGuess
from partmotion_core.fit.screw_fit import fibonacci_directions
from partmotion_core.rigid import Motion, compose, inverse, kabsch, move, rotation_about

SEED_SPACINGS = 3.0  # a seed lies this many point spacings from the other cloud
LAND_SPACINGS = 2.0  # a seed moved within this many spacings of the other cloud is explained
MIN_SUPPORT = 12  # seeds a candidate must explain in each cloud to name a part
CHUNK_POINTS = 16  # seeds of a chunk the direction search scores
HINGE_DIRECTIONS, SLIDE_DIRECTIONS = 96, 256  # axis directions searched per chunk
KEPT = 2  # candidates kept per chunk, joint and type
TIE_COST = 0.1  # costs this close explain a seed equally well (_Seeds._owners)
BOUNDARY_COST = 0.5  # per pair of neighbouring seeds two picks split (_Seeds.score)
CLAIM_COST = 0.3  # what a seed costs a joint where the learned model gives it to another
PER_JOINT = 8  # candidates per joint the joint choice weighs
VOTED = 4  # per axis sign of a hinge's start, the pivots voted for most (_voted)
VOTED_KEPT = 2  # of those, the candidates the joint choice weighs beside the search's
BEAM = 64  # partial choices the joint choice keeps
NORMAL_AGREEMENT = np.cos(np.radians(20.0))  # |cos| of the angle between a moved normal and its match


@dataclass
class Candidate:
    """A joint's motion as one hypothesis: its start for the fit, its motion from I1 to I2 (its
    carrier's included) and the joint whose part carries it (-1: the static body)."""

    guess: InitialGuess
    motion: Motion
    parent: int = -1


def _ride(
    picks: dict[int, Candidate | None],
    seeds: _Seeds,
    starts: dict[int, list[InitialGuess]],
    dphi: dict[int, float],
    off2: np.ndarray,
) -> None:
    """A joint left without a part of its own may ride on a part chosen: searched carried by each,
    and picked (in place) where that explains clearly more."""
    for j in [j for j in starts if picks.get(j) is None]:
        unexplained = seeds.explained(picks.values()) > 0.5
        carried = [
            c
            for p in picks.values()
            if p is not None
            for c in _carried(p, seeds, unexplained, starts[j], dphi[j], off2)
        ]
        scores = [seeds.score(picks | {j: c}) for c in carried]
        if carried and seeds.score(picks) - min(scores) >= MIN_SUPPORT / 2:
            picks[j] = carried[int(np.argmin(scores))]


@dataclass
class Together:
    """Starts for every moving joint chosen together, and each joint's parent (-1: the static body)."""

    starts: dict[int, list[InitialGuess]]
    parent: dict[int, int]


def associate(
    c1: Cloud, c2: Cloud, dphi: dict[int, float], starts: dict[int, list[InitialGuess]]
) -> Together:
    """Starts for every moving joint chosen together (the module docstring). starts: per joint the
    caller's guesses, one per type it may be; a joint no candidate supports keeps the caller's."""
    gap = max(c1.gap, c2.gap)
    # the distances themselves, hidden points too: every joint moving from one camera measured
    # 0.525x on the kitchen objects and 0.154x on the doors, against 0.534x and 0.164x with the
    # staying costs capped as the joints' fits take them (the cabinet of four doors: 0.86x, 0.58x)
    stay1, _ = c2.tree.query(c1.points)
    stay2, _ = c1.tree.query(c2.points)
    seeds1, seeds2 = stay1 > SEED_SPACINGS * gap, stay2 > SEED_SPACINGS * gap
    if seeds1.sum() < MIN_SUPPORT or seeds2.sum() < MIN_SUPPORT:
        return Together(starts, {j: -1 for j in starts})
    # where a moved part can land: the other cloud's points off this one (a part moved onto the
    # static body, which both clouds show, explains nothing)
    off1, off2 = stay1 > LAND_SPACINGS * gap, stay2 > LAND_SPACINGS * gap
    seeds = _Seeds(c1, c2, seeds1, seeds2, off1, off2, gap, _claims(starts, seeds1))
    n_chunks = min(4 * len(starts) + 2, 24)
    chunks1 = _chunks(c1.points, seeds1, n_chunks)
    landing = [c2.points[k].mean(0) for k in _chunks(c2.points, seeds2, n_chunks)]
    voters = c1.points[seeds1], c2.points[seeds2]
    options: dict[int, list[Candidate]] = {}
    for j, gs in starts.items():
        found = [Candidate(g, Params.of(g).motion(dphi[j])) for g in gs]
        voted = [c for g in gs for c in _voted(g, *voters, dphi[j], gap)]
        for g in gs:
            for chunk in chunks1:
                found += _search(
                    c1.points[chunk],
                    c1.normals[chunk],
                    c1.flat[chunk],
                    seeds.land2,
                    landing,
                    g,
                    dphi[j],
                    gap,
                )
        # the votes' best beside the search's, not in place of them
        options[j] = _best(found, seeds, dphi[j], PER_JOINT) + _best(voted, seeds, dphi[j], VOTED_KEPT)
    picks = _select(options, seeds, sorted(starts, key=lambda j: -abs(dphi[j])))
    _ride(picks, seeds, starts, dphi, off2)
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
    return Together(out, {j: picks[j].parent if picks.get(j) is not None else -1 for j in starts})


class _Seeds:
    """The seeds of both clouds and what a candidate's motion leaves unexplained of them: per
    seed a cost in 0 (it lands on the other cloud's landing points) to 1 (it does not)."""

    def __init__(
        self, c1: Cloud, c2: Cloud, seeds1, seeds2, off1, off2, gap: float, claims: dict[int, np.ndarray]
    ):
        self.c1, self.c2, self.gap = c1, c2, gap
        self.land1, self.land2 = _Land(c1, off1), _Land(c2, off2)  # where I2's, I1's seeds land
        # per joint, I1's seeds its start's part claims for another joint and not for it: a seed
        # this joint explains costs CLAIM_COST there (two joints turned by nearly the same angle
        # explain each other's parts about equally; the learned model's parts then decide)
        self.claimed_by_others = claims
        self.p1, self.n1, self.f1 = c1.points[seeds1], c1.normals[seeds1], c1.flat[seeds1]
        self.p2, self.n2, self.f2 = c2.points[seeds2], c2.normals[seeds2], c2.flat[seeds2]
        self.i1, self.i2 = np.flatnonzero(seeds1), np.flatnonzero(seeds2)
        # neighbouring seeds (two spacings apart) in each cloud, as index pairs into the seeds
        pairs1 = np.array(sorted(cKDTree(self.p1).query_pairs(2 * gap)), int).reshape(-1, 2)
        pairs2 = np.array(sorted(cKDTree(self.p2).query_pairs(2 * gap)), int).reshape(-1, 2) + len(self.p1)
        both = np.concatenate([pairs1, pairs2])
        self.pairs = (both[:, 0], both[:, 1])
        self._costs: dict[int, tuple[Candidate, np.ndarray]] = {}
        self._fits: dict[tuple[str, float], JointFit] = {}

    def cost(self, c: Candidate) -> np.ndarray:
        # keyed by identity: the candidate is kept beside its cost, so no id is reused
        if id(c) not in self._costs:
            back = inverse(c.motion)
            d = np.concatenate(
                [
                    self.land2.distance(move(self.p1, c.motion), self.n1 @ c.motion.rotation.T, self.f1),
                    self.land1.distance(move(self.p2, back), self.n2 @ back.rotation.T, self.f2),
                ]
            )
            cost = np.minimum(1.0, 0.5 * (d / (LAND_SPACINGS * self.gap)) ** 2)  # 0.5 at the landing distance
            other = self.claimed_by_others.get(c.guess.joint)
            if other is not None:
                cost[: len(self.p1)] = np.where(
                    other, np.maximum(cost[: len(self.p1)], CLAIM_COST), cost[: len(self.p1)]
                )
            self._costs[id(c)] = (c, cost)  # c kept alive: its id names it
        _, cost = self._costs[id(c)]
        return cost

    def fit(self, type: str, dphi: float) -> JointFit:
        """One joint's fit machinery for a type and a motion (its Gauss–Newton refines candidates)."""
        if (type, dphi) not in self._fits:
            ones1, ones2 = np.ones(len(self.c1.points), bool), np.ones(len(self.c2.points), bool)
            self._fits[type, dphi] = JointFit(self.c1, self.c2, ones1, ones2, dphi, False)
        return self._fits[type, dphi]

    def in_cloud(self, per_seed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A per-seed mask as masks over the whole of I1 and of I2."""
        m1, m2 = np.zeros(len(self.c1.points), bool), np.zeros(len(self.c2.points), bool)
        m1[self.i1], m2[self.i2] = per_seed[: len(self.i1)], per_seed[len(self.i1) :]
        return m1, m2

    def score(self, picks: dict[int, Candidate | None]) -> float:
        """What a choice of picks leaves unexplained: the seeds' costs (each its best pick's) plus
        BOUNDARY_COST per pair of neighbouring seeds that different picks explain. A rigid part
        is explained by one motion; two slightly different motions would cover one part's seeds
        better than either alone, interleaved, and a part riding on it would take a slice."""
        chosen = [c for c in picks.values() if c is not None]
        if not chosen:
            return float(len(self.p1) + len(self.p2))
        best, owner, clear = self._owners(chosen)
        i, k = self.pairs
        # a boundary between two parts each clearly explained by its own motion; seeds two
        # motions explain about alike (a hinge band, two doors turned alike) cost nothing
        split = (best[i] < 0.5) & (best[k] < 0.5) & (owner[i] != owner[k]) & clear[i] & clear[k]
        # a part touches the part it rides on: that boundary costs nothing
        joint = np.array([c.guess.joint for c in chosen])
        parent = np.array([c.parent for c in chosen])
        nested = (parent[owner[i]] == joint[owner[k]]) | (parent[owner[k]] == joint[owner[i]])
        split &= ~nested
        return float(best.sum() + BOUNDARY_COST * split.sum())

    def explained(self, picks) -> np.ndarray:
        """Per seed the lowest cost of the picks (1 where no pick explains it)."""
        out = np.ones(len(self.p1) + len(self.p2))
        for c in picks:
            if c is not None:
                out = np.minimum(out, self.cost(c))
        return out

    def _owners(self, chosen: list[Candidate]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per seed the lowest cost of the chosen, the index of the one it goes to, and whether
        that one explains it clearly (TIE_COST better than every other). A child's motion is its
        parent's near the child's axis: what a parent explains within TIE_COST of its child
        stays the parent's."""
        costs = np.stack([self.cost(c) for c in chosen])
        joint = [c.guess.joint for c in chosen]
        for k, c in enumerate(chosen):
            if c.parent in joint:  # the child gives its parent the seeds they explain alike
                p = joint.index(c.parent)
                costs[k] = np.where(
                    costs[k] >= costs[p] - TIE_COST, np.maximum(costs[k], costs[p] + 1e-9), costs[k]
                )
        best, owner = costs.min(0), costs.argmin(0)
        ranked = np.sort(costs, axis=0)
        clear = ranked[1] > ranked[0] + TIE_COST if len(chosen) > 1 else np.ones(costs.shape[1], bool)
        return best, owner, clear

    def owner(self, picks: dict[int, Candidate | None]) -> np.ndarray:
        """Per seed the joint of the pick it goes to (_owners; -1: none explains it)."""
        joints = [j for j, c in picks.items() if c is not None]
        if not joints:
            return np.full(len(self.p1) + len(self.p2), -1)
        best, owner, _ = self._owners([picks[j] for j in joints])
        return np.where(best < 0.5, np.array(joints)[owner], -1)


def _voted(
    g: InitialGuess, seeds1: np.ndarray, seeds2: np.ndarray, dphi: float, gap: float
) -> list[Candidate]:
    """A hinge's candidates with the start's axis (both signs) and the pivots the seeds vote for
    most (geometry.voted_pivots): a part turned far (a door swung past 90°) lands nowhere near
    where a chunk's search from a pivot a decimetre off puts it."""
    if g.type == PRISMATIC:
        return []
    out = []
    for axis in (g.axis, -g.axis):
        for pivot in voted_pivots(rotation_about(axis, g.scale * dphi), axis, seeds1, seeds2, gap, VOTED):
            v = InitialGuess(g.joint, g.type, axis, pivot, scale=g.scale)
            out.append(Candidate(v, Params.of(v).motion(dphi)))
    return out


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
    """The n candidates that explain the most seeds alone, each grown from its chunk to the seeds
    it explains (_grow), of those whose hinge touches its part."""

    def gain(c: Candidate) -> float:
        return float((1.0 - seeds.cost(c)).sum()) if _hinge_on_part(c, seeds, dphi) else 0.0

    first = sorted(found, key=gain, reverse=True)[: 2 * n]
    grown = sorted((_grow(c, seeds, dphi) for c in first), key=gain, reverse=True)
    return [c for c in grown[:n] if gain(c) > 0]


def _grow(c: Candidate, seeds: _Seeds, dphi: float, rounds: int = 4) -> Candidate:
    """A candidate on the static body refined by the fit's Gauss–Newton (point-to-plane, the
    joint's own degrees of freedom) on all the seeds it explains in both clouds, not only its
    chunk's, while that explains more: a chunk's few points leave the axis some degrees off,
    which far from the chunk is a spacing or more."""
    fit = seeds.fit(c.guess.type, dphi)
    for _ in range(rounds):
        cost = seeds.cost(c)
        steer1, steer2 = seeds.in_cloud(cost < 0.5)
        if steer1.sum() < CHUNK_POINTS // 2 or steer2.sum() < CHUNK_POINTS // 2:
            break
        # steered by the seeds connected to those it explains too: on its own explained seeds a
        # motion some degrees off keeps only the points it already fits
        all1, all2 = seeds.in_cloud(np.ones(len(cost), bool))
        steer1 = flood(seeds.c1.points, steer1, all1, 3 * seeds.gap)
        steer2 = flood(seeds.c2.points, steer2, all2, 3 * seeds.gap)
        params = fit.gauss_newton(Params.of(c.guess), steer1, steer2, iters=4)
        if not finite(params):
            break
        new = Candidate(replace(c.guess, axis=params.axis, pivot=params.pivot), params.motion(dphi))
        if (1.0 - seeds.cost(new)).sum() <= (1.0 - cost).sum():
            break
        c = new
    return c


def _hinge_on_part(c: Candidate, seeds: _Seeds, dphi: float) -> bool:
    """A hinge's axis runs along its part's edge or through it (a door, a lid, a blade): the part's
    seeds nearest the axis lie about where a point starts to move a seed's distance, not farther.
    A candidate that carries one panel onto another's place about a far axis fails this."""
    if c.guess.type == PRISMATIC:
        return True
    part = seeds.p1[seeds.cost(c)[: len(seeds.p1)] < 0.5]
    if not len(part):
        return False
    axis, pivot = c.guess.axis, c.guess.pivot
    off = part - pivot
    r = np.linalg.norm(off - np.outer(off @ axis, axis), axis=1).min()
    return bool(r <= (SEED_SPACINGS + 3.0) * seeds.gap / max(abs(dphi * c.guess.scale), 1e-3))


@dataclass
class _Choice:
    """A partial choice of the beam search: its picks and what they leave unexplained."""

    score: float
    picks: dict[int, Candidate | None]


def _select(
    options: dict[int, list[Candidate]], seeds: _Seeds, order: list[int]
) -> dict[int, Candidate | None]:
    """One candidate per joint (or none) that together explain the seeds best (_Seeds.score): a
    beam search over the joints in `order`, BEAM partial choices kept at each step."""
    beam = [_Choice(seeds.score({}), {})]
    for j in order:
        grown = []
        for b in beam:
            grown.append(_Choice(b.score, b.picks | {j: None}))
            for c in options[j]:
                after = seeds.score(b.picks | {j: c})
                if b.score - after >= MIN_SUPPORT / 2:  # a part must explain seeds of its own
                    grown.append(_Choice(after, b.picks | {j: c}))
        grown.sort(key=lambda b: b.score)
        beam = grown[:BEAM]
    best, *_ = beam
    return best.picks


def _chunks(points: np.ndarray, mask: np.ndarray, n: int) -> list[np.ndarray]:
    """The masked points cut into at most n compact chunks (farthest-point centres, each point to
    its nearest), as index arrays; chunks of fewer than CHUNK_POINTS / 2 points are dropped."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    n = max(1, min(n, len(idx) // CHUNK_POINTS))  # chunks of CHUNK_POINTS seeds or more
    centres = [idx[0]]
    d = np.linalg.norm(points[idx] - points[idx[0]], axis=1)
    for _ in range(n - 1):
        centres.append(idx[int(np.argmax(d))])
        d = np.minimum(d, np.linalg.norm(points[idx] - points[centres[-1]], axis=1))
    _, owner = cKDTree(points[centres]).query(points[idx])
    return [idx[owner == k] for k in range(len(centres)) if (owner == k).sum() >= CHUNK_POINTS // 2]


def _search(
    chunk: np.ndarray,
    normals: np.ndarray,
    flat: np.ndarray,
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
    sub, sub_normals, sub_flat = chunk[pick], normals[pick], flat[pick]
    m1 = chunk.mean(0)
    amount = g.scale * dphi
    if g.type == PRISMATIC:
        axes = fibonacci_directions(SLIDE_DIRECTIONS)
        rots, ts = np.repeat(np.eye(3)[None], len(axes), axis=0), amount * axes
    else:
        dirs, m2 = fibonacci_directions(HINGE_DIRECTIONS), np.asarray(landing)
        axes, rots, ts = [], [], []
        for u in dirs:
            rot = rotation_about(u, amount)
            c = hinge_pivots(rot, m2 - rot @ m1, u)
            axes += [u] * len(c)
            rots += [rot] * len(c)
            ts.append(c - c @ rot.T)
        axes, rots, ts = np.array(axes), np.array(rots), np.concatenate(ts)
    moved = np.einsum("mij,nj->mni", rots, sub) + ts[:, None]
    turned = np.einsum("mij,nj->mni", rots, sub_normals)
    d = land.distance(moved.reshape(-1, 3), turned.reshape(-1, 3), np.tile(sub_flat, len(axes))).reshape(
        len(axes), -1
    )
    d = np.minimum(d, 3 * LAND_SPACINGS * gap)  # a point with no match costs the same, however far
    score = np.sort(d, axis=1)[:, : max(1, int(0.8 * d.shape[1]))].mean(1)
    out = []
    for k in np.argsort(score)[:KEPT]:
        axis, rot, t = _polish(chunk, land.tree, g.type, amount, axes[k], rots[k], ts[k], gap)
        pivot = m1 if g.type == PRISMATIC else hinge_pivot(rot, t, axis)
        out.append(Candidate(InitialGuess(g.joint, g.type, axis, pivot, None, g.scale), Motion(rot, t)))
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
            points, normals = move(points, carried), normals @ carried.rotation.T
        self.points, self.normals, self.flat, self.tree = points, normals, cloud.flat[off], cKDTree(points)

    def distance(self, x: np.ndarray, normals: np.ndarray, flat: np.ndarray) -> np.ndarray:
        """Distance of x (with its normals, and whether they are flat) to the nearest landing
        point; infinite where both surfaces are flat and their normals disagree by more than
        NORMAL_AGREEMENT (one flat panel moved onto another's plane at an angle is not that panel)."""
        d, j = self.tree.query(x)
        agree = np.abs(np.einsum("ij,ij->i", normals, self.normals[j])) >= NORMAL_AGREEMENT
        return np.where(agree | ~(flat & self.flat[j]), d, np.inf)


def _carried(pick: Candidate, seeds: _Seeds, unexplained, gs, dphi: float, off2) -> list[Candidate]:
    """Candidates for a joint (its starts gs) as a child of the part `pick`: its own motion searched
    against I2's landing points taken back by the part's motion, on the seeds still unexplained."""
    c1, c2 = seeds.c1, seeds.c2
    free1, _ = seeds.in_cloud(unexplained)
    if free1.sum() < MIN_SUPPORT:
        return []
    land = _Land(c2, off2, inverse(pick.motion))
    landing = [land.points.mean(0)] + [
        move(c2.points[k], inverse(pick.motion)).mean(0) for k in _chunks(c2.points, off2, 12)
    ]
    out = []
    for g in gs:
        for chunk in _chunks(c1.points, free1, 12):
            for own in _search(
                c1.points[chunk], c1.normals[chunk], c1.flat[chunk], land, landing, g, dphi, seeds.gap
            ):
                out.append(Candidate(own.guess, compose(pick.motion, own.motion), pick.guess.joint))
    return out
