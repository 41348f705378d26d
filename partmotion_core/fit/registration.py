"""The static body registered between the frames: how the sensor moved, as the object sees it.

A camera that moved between the two frames makes the whole object look moved. The static body is
what agrees under one rigid motion of the frames: most of the object, its surroundings, whatever
no joint moved. The registration is a robust point-to-plane ICP (Cauchy weights whose scale
shrinks from a few percent of the object to about a spacing, so a moving part, a side only one
frame saw and flying pixels stop pulling), from the identity, from a caller's guess, and where
the identity does not hold from a few turned starts around the clouds' centroids, and again on
what the best optimum leaves. Its agreement is the share of each cloud's points lying on the
other after the motion (the static body's share of the view). Of the optima agreeing nearly as
well as the best, the one that moved the scene least is the static body's: a part may be larger
than its body (a door's leaf), but a camera turns less than a door opens. Where a part both is
the larger and moved less than the camera, the wrong set wins: a guess from the robot's tf
(camera_motion) settles it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partmotion_core.fit.geometry import Cloud
from partmotion_core.rigid import (
    IDENTITY,
    Motion,
    compose,
    inverse,
    move,
    rotation_angle_deg,
    rotations,
    skew,
)

# a point lies on the other cloud within this many spacings of its surface: tight, so that a
# plane slid along itself (a wrong optimum) agrees less than the static body laid on itself
AGREE_SPACINGS = 1.0
TURNS_DEG = 12.0  # the turned starts: this many degrees about each axis, either way
COARSE_POINTS = 384  # of the second cloud, each start's coarse ICP works on
COARSE_STEPS, FINE_STEPS = 14, 20
START_SIGMA = 0.05  # of the object's extent: the Cauchy scale the coarse ICP starts at
POINT_WEIGHT = 0.1  # a small point-to-point term keeps planes from sliding along themselves
# less of the clouds agreeing than this under the motion found: no shared static body (real pairs
# measured agree at 0.14 or more under their true motion: a door larger than its frame, one camera)
MIN_AGREEMENT = 0.1
# this much agreeing at the identity, and the identity an optimum (a few tight ICP steps from it
# move the scene by less than LOCAL_SPACINGS, or gain less than LOCAL_GAIN times its agreement):
# still. The ICP run on from a still pair may walk off onto a large moving part.
STILL_SHARE = 0.15
LOCAL_STEPS, LOCAL_SPACINGS, LOCAL_GAIN = 5, 2.5, 1.2
RIVAL_SPACINGS = 1.0  # a still pair whose tight steps moved the scene this far has a rival motion
RIVAL_GAIN = 2.0  # as has one where a set of the rest within the bound agrees this many times better
# an optimum this share of whose agreeing points agree under no better one is a rigid set of its own
OWN_FRACTION = 0.3
KEEP_SHARE = 0.6  # the rigid sets agreeing this well beside the best are the static body's candidates
MIN_REST_SHARE = 0.1  # the best set's points taken away, this much of both clouds left is searched
FINAL_STEPS, FINAL_ROUNDS = 30, 3
TRIM_SPACINGS = 2.0  # the final steps work on the points lying this near c1's surface
GUESS_SPACINGS = 4.0
STATIC_SPACINGS = 0.5  # a correction on the fit's static body that moves the scene less changes nothing


@dataclass(frozen=True)
class CameraMotion:
    """Frame 2 -> frame 1 (x1 = R x2 + t): the sensor's motion between the frames as the static
    body shows it. source: "still" (the identity: the frames are one sensor frame), "registered"
    (found by the registration) or "given" (the caller's guess, refined). agreement: the share of
    both clouds' points lying on the other under it. rival: for a still one, the small motion
    the registration could not tell from it (a camera that moved by about a spacing, or a large
    part pulling the ICP along), for the fits to judge; None where there is none."""

    rotation: np.ndarray
    translation: np.ndarray
    source: str
    agreement: float
    rival: CameraMotion | None = None

    @property
    def moved(self) -> bool:
        return self.source != "still"

    @property
    def angle_deg(self) -> float:
        return _angle(self.rotation)

    @property
    def distance(self) -> float:
        """How far the second frame's origin (its sensor, for a cloud in the camera's frame) lies
        from the first's."""
        return float(np.linalg.norm(self.translation))


STILL = CameraMotion(np.eye(3), np.zeros(3), "still", float("nan"))


@dataclass(frozen=True)
class Agreement:
    """How two clouds agree under a motion of c2: which points of each lie on the other's surface,
    and the share of both that do."""

    on1: np.ndarray
    on2: np.ndarray

    @property
    def share(self) -> float:
        return float((self.on1.mean() + self.on2.mean()) / 2)


def agreeing(c1: Cloud, c2: Cloud, rt: Motion) -> Agreement:
    """Which points of both clouds lie on the other cloud's surface with c2 moved by rt."""
    near = AGREE_SPACINGS * max(c1.gap, c2.gap)
    d2 = c1.surface_distance(move(c2.points, rt), cap=np.full(len(c2.points), near))
    d1 = c2.surface_distance(move(c1.points, inverse(rt)), cap=np.full(len(c1.points), near))
    return Agreement(d1 < near, d2 < near)


def agreement(c1: Cloud, c2: Cloud, rt: Motion) -> float:
    """The share of both clouds' points lying on the other cloud's surface with c2 moved by rt."""
    return agreeing(c1, c2, rt).share


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (np.cross's axis handling costs more than the product here)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def icp_starts(c1: Cloud, x: np.ndarray, starts: list[Motion], sigmas: np.ndarray) -> list[Motion]:
    """Robust point-to-plane ICP of the points x (of frame 2) onto c1's surface from each start,
    one Gauss–Newton step per Cauchy scale in sigmas, every start stepped together."""
    rot = np.stack([r for r, _ in starts])
    t = np.stack([v for _, v in starts])
    live = np.ones(len(starts), bool)  # a start left with under six points near c1 stops there
    for sigma in sigmas:
        y = np.einsum("sij,nj->sni", rot, x) + t[:, None]
        d, j = c1.tree.query(y, distance_upper_bound=4 * sigma + c1.local_max)
        ok = np.isfinite(d)
        live &= ok.sum(1) >= 6
        if not live.any():
            break
        j = np.where(ok, j, 0)
        p, n = c1.points[j], c1.normals[j]
        e = y - p
        r = (e * n).sum(-1)
        # the weight from the distance to the surface, not to its plane: a point beyond the
        # other cloud's edge (a side only this frame saw) lies off it however flat it is
        off = np.sqrt(r**2 + np.maximum(0.0, np.where(ok, d, 0.0) - c1.local[j]) ** 2)
        w = np.where(ok, 1.0 / (1.0 + (off / sigma) ** 2), 0.0)
        # rows: d r / d(w, v) for x' = x + w × x + v, point-to-plane and (weighted) point-to-point
        a = np.concatenate([_cross(y, n), n], axis=2)
        h = np.einsum("sni,snj->sij", a * w[..., None], a)
        g = np.einsum("sni,sn->si", a * w[..., None], r)
        # point-to-point: component k's row is (y × e_k, e_k), whose sums over k are closed forms
        wp = POINT_WEIGHT * w
        swy = np.einsum("sn,sni->si", wp, y)
        h[:, :3, :3] += np.einsum("sn,sn->s", wp, (y * y).sum(-1))[:, None, None] * np.eye(3)
        h[:, :3, :3] -= np.einsum("sni,snj->sij", y * wp[..., None], y)
        h[:, :3, 3:] += skew(swy)
        h[:, 3:, :3] -= skew(swy)
        h[:, 3:, 3:] += wp.sum(1)[:, None, None] * np.eye(3)
        g[:, :3] += np.einsum("sn,sni->si", wp, _cross(y, e))
        g[:, 3:] += np.einsum("sn,sni->si", wp, e)
        step = -np.linalg.solve(h + 1e-9 * np.eye(6), g[..., None])[..., 0] * live[:, None]
        turn = rotations(step[:, :3])
        rot, t = turn @ rot, np.einsum("sij,sj->si", turn, t) + step[:, 3:]
    return [Motion(r, v) for r, v in zip(rot, t)]


def icp(c1: Cloud, x: np.ndarray, rt: Motion, sigmas: np.ndarray) -> Motion:
    """icp_starts from one start."""
    (found,) = icp_starts(c1, x, [rt], sigmas)
    return found


def _turned_starts(x: np.ndarray, onto: np.ndarray, turned: bool = True) -> list[Motion]:
    """x's centroid laid on onto's, x unturned and (turned) turned by TURNS_DEG about each axis."""
    m1, m2 = onto.mean(0), x.mean(0)
    turns = [np.zeros(3)]
    if turned:
        turns += [s * np.radians(TURNS_DEG) * e for e in np.eye(3) for s in (1, -1)]
    return [Motion(rot, m1 - rot @ m2) for rot in rotations(np.array(turns))]


def _angle(rot: np.ndarray) -> float:
    """The turn of a rotation, degrees."""
    return rotation_angle_deg(rot, np.eye(3))


@dataclass(frozen=True)
class Optimum:
    """One of the ICP's local optima: the motion, where it came from ("still": the identity;
    "registered") and which points agree under it."""

    motion: Motion
    source: str
    agreed: Agreement

    @property
    def agreement(self) -> float:
        return self.agreed.share


class _Search:
    """The ICP's local optima between two clouds: each a rigid set of the scene laid on itself
    (the static body, or a part that moved with its own motion), with its agreement."""

    def __init__(self, c1: Cloud, c2: Cloud):
        self.c1, self.c2 = c1, c2
        self.extent = float((c1.points.max(0) - c1.points.min(0)).max())
        self.floor = max(c1.gap, c2.gap)
        self.near = AGREE_SPACINGS * self.floor
        self.fine = np.geomspace(2 * self.floor, 0.5 * self.floor, FINE_STEPS)
        self.coarse = np.geomspace(max(START_SIGMA * self.extent, self.floor), self.floor, COARSE_STEPS)
        self.found: list[Optimum] = []

    def add(self, rt: Motion, source: str, x: np.ndarray | None = None, onto: Cloud | None = None) -> None:
        """rt refined (on x onto a cloud: the whole of c2 onto c1 unless given) and kept, unless an
        optimum found before is the same."""
        rt = icp(onto or self.c1, self.c2.points if x is None else x, rt, self.fine)
        for o in self.found:
            same = rotation_angle_deg(rt.rotation, o.motion.rotation) < 1.0
            if same and self.size(compose(rt, inverse(o.motion))) < 2 * self.floor:
                return
        self.found.append(Optimum(rt, source, agreeing(self.c1, self.c2, rt)))

    def distinct(self, bound: tuple[float, float] | None = None) -> list[Optimum]:
        """The optima (within bound, where given) that are rigid sets of their own, best first: one
        whose agreeing points mostly agree under a better one too is that set slid along its planes
        (a wrong optimum), not another set."""
        out, covered = [], np.zeros(len(self.c2.points), bool)
        within = [f for f in self.found if bound is None or _within(self.c1, self.c2, f.motion, bound)]
        for f in sorted(within, key=lambda f: -f.agreement):
            on = f.agreed.on2
            if not out or (on & ~covered).sum() >= OWN_FRACTION * on.sum():
                out.append(f)
            covered |= on
        return out

    def size(self, rt: Motion) -> float:
        """How far a motion moves the scene: c2's centroid's displacement plus its turn at half the
        object's extent."""
        m = self.c2.points.mean(0)
        (moved,) = move(m[None], rt)
        return float(np.linalg.norm(moved - m) + np.radians(_angle(rt.rotation)) * self.extent / 2)

    def search(
        self, x: np.ndarray, onto: Cloud, keep: int, fine: np.ndarray | None = None, turned: bool = True
    ) -> None:
        """The (turned) starts of x onto a cloud, coarse; the `keep` whose points lie best on it
        refined (on fine onto the cloud where given, else on the whole of c2 onto c1)."""
        starts = icp_starts(onto, x, _turned_starts(x, onto.points, turned), self.coarse)
        share = [float((onto.surface_distance(move(x, rt)) < self.near).mean()) for rt in starts]
        for k in np.argsort(share)[::-1][:keep]:
            self.add(starts[k], "registered", fine, None if fine is None else onto)

    def peel(self, turned: bool = True) -> None:
        """The best optimum's points taken away and the rest searched (from turned starts too): the
        second rigid set (the static body, where a part is the larger)."""
        best = max(self.found, key=lambda f: f.agreement).motion
        rest2 = self.c1.surface_distance(move(self.c2.points, best)) >= self.near
        rest1 = self.c2.surface_distance(move(self.c1.points, inverse(best))) >= self.near
        if min(rest1.sum(), rest2.sum()) < MIN_REST_SHARE * len(self.c2.points):
            return
        # refined on the rest alone: the whole clouds' best set, a few spacings off, pulls it along
        x = self.c2.points[rest2]
        self.search(x[:: max(1, len(x) // COARSE_POINTS)], Cloud(self.c1.points[rest1]), 1, x, turned)


def sensor_shift(c1: Cloud, c2: Cloud, rt: Motion) -> float:
    """How far the sensor moved under rt: from the first frame's viewpoint to the second's, where
    both clouds have one, else how far the second frame's origin lies from the first's (its
    sensor, for a cloud in the camera's frame)."""
    if c1.view is None or c2.view is None:
        return float(np.linalg.norm(rt.translation))
    (seen_from,) = move(c2.view.viewpoint[None], rt)
    return float(np.linalg.norm(seen_from - c1.view.viewpoint))


def _within(c1: Cloud, c2: Cloud, rt: Motion, bound: tuple[float, float]) -> bool:
    """Whether a motion moves the sensor by at most bound's metres and turns it by at most its
    degrees."""
    shift, turn = bound
    return bool(sensor_shift(c1, c2, rt) <= shift and _angle(rt.rotation) <= turn)


def register(
    c1: Cloud, c2: Cloud, guess: Motion | None = None, bound: tuple[float, float] | None = None
) -> CameraMotion:
    """The camera motion between the frames (frame 2 -> frame 1; module docstring).

    With a guess: the guess refined. Otherwise still where STILL_SHARE of the clouds agree at the
    identity and it is an optimum (a still camera leaves the static body exactly in place), with
    a rival for the fits to judge where the registration cannot rule one out (_still); else the
    ICP's optima from the identity and turned starts are the rigid sets of the scene (less those
    that are a better one slid along its planes), and of those within bound (metres, degrees)
    agreeing at least KEEP_SHARE as well as the best, the one that moved the least is the static
    body's (a door may be larger than its frame, but a camera turns less than a door opens);
    where none is, the one within the bound that agrees best."""
    sr = _Search(c1, c2)
    rest = Optimum(IDENTITY, "still", agreeing(c1, c2, IDENTITY))
    at_rest = rest.agreement
    sr.found.append(rest)
    # a few tight steps from the identity: a still camera leaves the static body exactly in place,
    # so the identity is an optimum; a camera that moved a little leaves it sliding onto more
    # agreement (a still one's large moving part may pull it along, gaining little)
    # (on what the first frame's sensor could see: a side only the second saw slides it too)
    seen = slice(None) if c1.view is None else ~c1.hidden(c2)
    local = icp(c1, c2.points[seen], IDENTITY, np.full(LOCAL_STEPS, 0.5 * sr.floor))
    optimum = sr.size(local) < LOCAL_SPACINGS * sr.floor or agreement(c1, c2, local) <= LOCAL_GAIN * at_rest
    if guess is None and at_rest >= STILL_SHARE and optimum:
        return _still(sr, at_rest, local, bound)
    x = c2.points[:: max(1, len(c2.points) // COARSE_POINTS)]
    if guess is not None:  # off by centimetres: the coarse steps from a few spacings, then refined
        rt = icp(c1, x, guess, np.geomspace(GUESS_SPACINGS * sr.floor, sr.floor, COARSE_STEPS))
        (rot, t), source = icp(c1, c2.points, rt, sr.fine), "given"
    else:
        sr.add(IDENTITY, "registered")
        sr.search(x, c1, 2)
        sr.peel()
        if not optimum:  # the camera moved
            sr.found = [f for f in sr.found if f.source != "still"]
        # a motion beyond the bound is no camera's (a large part laid on itself); all beyond: the
        # refusal says so
        sets = sr.distinct()
        within = [f for f in sets if bound is None or _within(c1, c2, f.motion, bound)] or sets
        best = sets[0]
        # where every set agreeing nearly as well as the best is beyond the bound, the best within
        # it, if it agrees at all (else the best: refused as beyond the bound)
        fallback = max(within, key=lambda f: f.agreement)
        pool = [f for f in within if f.agreement >= KEEP_SHARE * best.agreement] or [
            fallback if fallback.agreement >= MIN_AGREEMENT else best
        ]
        chosen = min(pool, key=lambda f: sr.size(f.motion))
        (rot, t), source = chosen.motion, chosen.source
    if source == "still":
        return CameraMotion(np.eye(3), np.zeros(3), "still", at_rest)
    return _refined(sr, (rot, t), source)


def _still(sr: _Search, at_rest: float, local: Motion, bound: tuple[float, float] | None) -> CameraMotion:
    """The identity, and the rival motion the fits' pair loss judges it against where the
    registration cannot rule one out. What the identity leaves is searched: a set there within the
    bound that explains what agrees at the identity too (a camera that moved slid the scene's
    planes along themselves, shelves under a turn about their normal; or a leaf laid on itself,
    whose hinge side agrees under both) or agrees far better than it (the camera's motion, or a
    still pair's large part) is the rival; else the tight steps' slide, where it is a spacing.
    (From the unturned start alone: a third of the identity's cost, and what it must find, the
    rest of a scene the camera moved, lies within the coarse steps' reach of it.)"""
    sr.peel(turned=False)
    sets = sr.distinct(bound)
    covered = not any(f.source == "still" for f in sets)
    rivals = [f for f in sets if f.source != "still" and (covered or f.agreement >= RIVAL_GAIN * at_rest)]
    if rivals:
        rival = _refined(sr, rivals[0].motion, "registered")
    elif sr.size(local) >= RIVAL_SPACINGS * sr.floor:
        rival = _refined(sr, local, "registered", trim=False)
    else:
        rival = None
    return CameraMotion(np.eye(3), np.zeros(3), "still", at_rest, rival)


def _refined(sr: _Search, rt: Motion, source: str, trim: bool = True) -> CameraMotion:
    """rt after the final steps (_final_steps), with its agreement."""
    rt = _final_steps(sr, rt, trim)
    return CameraMotion(rt.rotation, rt.translation, source, agreement(sr.c1, sr.c2, rt))


def _final_steps(sr: _Search, rt: Motion, trim: bool = True) -> Motion:
    """The final steps, on what the first frame's sensor could see of the second's points (a side
    only the moved camera saw has nothing to lie on); trimmed to the rigid set rt lays on c1 (a
    large part a few spacings off pulls it), or on all of them for a still pair's slide of about a
    spacing (trimmed, it walks onto a part)."""
    c1, c2 = sr.c1, sr.c2
    for _ in range(FINAL_ROUNDS if trim else 1):
        seen = np.ones(len(c2.points), bool) if c1.view is None else ~c1.view.hidden(move(c2.points, rt))
        on = seen & (c1.surface_distance(move(c2.points, rt)) < TRIM_SPACINGS * sr.floor) if trim else seen
        if on.sum() < 6:
            break
        steps = FINAL_STEPS // FINAL_ROUNDS if trim else FINAL_STEPS
        rt = icp(c1, c2.points[on], rt, np.geomspace(sr.floor, 0.5 * sr.floor, steps))
    return rt


def on_static_body(static1: Cloud, c2: Cloud) -> Motion | None:
    """A last correction of a camera motion already applied to c2: the registration's final steps
    on the static body a fit found in the first cloud (its moving parts taken away, they no longer
    pull the motion). None where it moves the scene by less than STATIC_SPACINGS spacings."""
    sr = _Search(static1, c2)
    delta = _final_steps(sr, IDENTITY)
    return delta if sr.size(delta) >= STATIC_SPACINGS * sr.floor else None


CAMERA_MODES = ("auto", "still")
TRANSLATION_RANGE = (0.0, 5.0)  # metres: max_translation's range
ROTATION_RANGE = (0.0, 90.0)  # degrees: max_rotation's range


@dataclass(frozen=True)
class CameraConfig:
    """Whether the sensor may have moved between the frames: "auto" (the fit finds out, and says
    "still" where it did not) or "still" (the frames are one sensor frame: no registration). A
    motion found beyond max_translation (metres the sensor moved: from the first frame's viewpoint
    to the second's where both are given, else the second frame's origin, its sensor for a cloud
    in the camera's frame) or max_rotation (degrees) is refused."""

    mode: str = "auto"
    max_translation: float = 0.5
    max_rotation: float = 30.0

    def __post_init__(self):
        if self.mode not in CAMERA_MODES:
            raise ValueError(f"camera mode must be one of {', '.join(CAMERA_MODES)}, got '{self.mode}'")
        for name, value, (lo, hi) in (
            ("max_translation", self.max_translation, TRANSLATION_RANGE),
            ("max_rotation", self.max_rotation, ROTATION_RANGE),
        ):
            if not lo <= value <= hi:  # also refuses NaN
                raise ValueError(f"{name} must lie in {lo:g} to {hi:g}, got {value}")


def check_camera_motion(matrix) -> Motion | None:
    """A caller's camera motion guess (4, 4: frame 2 -> frame 1, a rigid transform) as (R, t), or
    None; ValueError with one sentence where it is no rigid transform."""
    if matrix is None:
        return None
    m = np.asarray(matrix, float)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise ValueError("camera_motion must be a finite 4x4 transform (frame 2 -> frame 1)")
    rot = m[:3, :3]
    if not np.allclose(m[3], [0, 0, 0, 1]) or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-4):
        raise ValueError(
            "camera_motion is no rigid transform: its rotation must be orthonormal, its last row 0 0 0 1"
        )
    if np.linalg.det(rot) < 0:
        raise ValueError("camera_motion is a reflection, not a rotation")
    return Motion(rot, m[:3, 3])


def register_pair(c1: Cloud, c2: Cloud, cfg: CameraConfig, guess: Motion | None = None) -> CameraMotion:
    """The camera motion of a pair whose camera may have moved (register, within cfg's bound);
    ValueError where the frames share no static body or the sensor moved beyond the bound."""
    bound = (cfg.max_translation, cfg.max_rotation)
    found = register(c1, c2, guess, bound)
    if found.agreement < MIN_AGREEMENT:
        raise ValueError(
            f"the two frames share no static body: at most {100 * found.agreement:.0f} % of their points "
            "agree under any camera motion; they do not show one object"
        )
    rt = Motion(found.rotation, found.translation)
    if not _within(c1, c2, rt, bound):
        moved = f"{sensor_shift(c1, c2, rt):.3g} m and {found.angle_deg:.3g} degrees"
        raise ValueError(
            f"the frames' static body agrees only with the camera moved by {moved}, beyond the bound "
            f"({cfg.max_translation:g} m, {cfg.max_rotation:g} degrees): the camera moved farther than "
            "allowed, or the frames do not show one object; refused"
        )
    return found


FREE_CAMERA = CameraConfig()  # the default: the camera may have moved, by the default bounds
