"""The public Predictor API: encode a frame pair once, predict the object at any poses.

    from partmotion_core import Predictor
    p = Predictor.load()                              # the shipped default checkpoint
    p = Predictor.load(refine=RefineConfig())         # or: each encode also fits the decoder to the pair
    state = p.encode(cloud1, pose1, cloud2, pose2)    # (N, 3) clouds in any metric frame
    clouds = p.predict(state, poses)                  # (Q,) or (Q, J) -> (Q, N1, 3)

Clouds of any size are resampled for the encoder; every point of cloud1 is moved, and outputs
are in the input frame. Poses are joint positions in joint units: radians, or metres for the
joints named prismatic in `encode`. `ScrewFitPredictor()` offers the same encode/predict calls
for the classical baseline (no learning). Every method also gives the joints it found:
`p.articulation(state)`, one EstimatedJoint per moving joint (axis, pivot, type, rate, part labels).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from partmotion_core.checkpoint import load_checkpoint
from partmotion_core.data.samples import canonical_frame
from partmotion_core.fit.articulation import (
    clearly_lower,
    fallback_articulation,
    fit_articulation,
    worse_than_staying,
)
from partmotion_core.fit.geometry import Cloud
from partmotion_core.fit.guesses import guess_from_rigid, guesses_from_decoded_screws, with_known_units
from partmotion_core.fit.joints import (
    PRISMATIC,
    REVOLUTE,
    Articulation,
    EstimatedJoint,
    InitialGuess,
    estimated_joint,
    moved_joints,
)
from partmotion_core.fit.refine import RefineConfig, refine_decoder
from partmotion_core.fit.registration import (
    FREE_CAMERA,
    STILL,
    CameraConfig,
    CameraMotion,
    check_camera_motion,
    register_pair,
)
from partmotion_core.fit.screw_fit import fit_screws
from partmotion_core.model import Encoding, MotionDecoder, PartMotionModel, move

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "default.pt"
MIN_POINTS = 64
# A door opening or a drawer sliding out changes a cloud's extent by well under this factor; two
# frames further apart in size, or not overlapping, do not show one object from one sensor.
MAX_EXTENT_RATIO = 3.0
# No joint moves a point farther from the object's centre than this many times its size: an answer
# that does is garbage (a pose far outside the observed ones, a fit gone astray) and is refused.
MAX_REACH = 2.0
MAX_JOINT_POSITION = 100.0  # rad or m: a frame's joint position beyond ± this is no position (1e300 is not)
_CHUNK = 32768  # decoder points per forward pass, bounds memory for dense clouds


@dataclass
class PairState:
    """An encoded frame pair: the cached grid plus what maps predictions back to the input frame."""

    encoding: Encoding
    cloud1: np.ndarray  # (N1, 3) input frame: the points every prediction moves
    center: np.ndarray  # canonical = (x - center) / scale
    scale: float
    pose1: np.ndarray  # (J,) joint units
    pose2: np.ndarray
    unit: np.ndarray  # (J,) joint units per canonical unit (scale for prismatic, 1 for revolute)
    prismatic: np.ndarray  # (J,) bool: joints measured in metres
    features: torch.Tensor  # (1, N1, C) decoder inputs of cloud1's points, computed once
    # this pair's refined decoder (Predictor.refine), else the trained one
    decoder: MotionDecoder | None = None
    camera: CameraMotion = STILL  # how the sensor moved between the frames (frame 2 -> frame 1)

    @property
    def n_joints(self) -> int:
        return len(self.pose1)


def _cloud(x, name: str, min_points: int = MIN_POINTS) -> np.ndarray:
    """x as an (N, 3) float array of finite points, at least min_points of them."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array of points, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    if len(a) < min_points:
        raise ValueError(f"{name} has {len(a)} points; at least {min_points} are needed")
    return a


def _pose(x, name: str) -> np.ndarray:
    a = np.atleast_1d(np.asarray(x, dtype=np.float64))
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name} must be a number or a 1-D vector of joint positions, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} is not finite")
    if np.abs(a).max() > MAX_JOINT_POSITION:
        raise ValueError(
            f"{name} {a.tolist()} lies beyond ±{MAX_JOINT_POSITION:g}, no joint position in radians or metres"
        )
    return a


def check_poses(n_joints: int, poses) -> np.ndarray:
    """Target poses as a (Q, J) array; ValueError when they do not fit the pair's joints."""
    q = np.asarray(poses, dtype=np.float64)
    if q.ndim == 0:
        q = q.reshape(1, 1)
    elif q.ndim == 1:
        q = q.reshape(-1, 1) if n_joints == 1 else q.reshape(1, -1)
    if q.ndim != 2 or q.shape[1] != n_joints or q.shape[0] == 0:
        raise ValueError(
            f"poses must be (Q, {n_joints}) for this pair's {n_joints} joint(s), got shape {np.shape(poses)}"
        )
    if not np.isfinite(q).all():
        raise ValueError("poses contain NaN or infinite values")
    return q


def check_pair(
    cloud1,
    pose1,
    cloud2,
    pose2,
    prismatic,
    max_joints: int,
    taker: str = "the fit",
    moving: bool = True,
    overlap: bool = True,
):
    """Validated (cloud1, pose1, cloud2, pose2, prismatic, typed) as arrays; ValueError with one
    sentence. prismatic: per joint True (metres), False (radians) or None (type not given; typed
    is False there and prismatic False). max_joints: the most joints `taker` takes, of those that
    moved (moving: a joint held still costs the fits nothing) or of all in the pose vector.
    overlap: the clouds must overlap in space (one sensor frame; a camera that may have moved is
    checked once registered, check_overlap)."""
    c1, c2 = _cloud(cloud1, "cloud1"), _cloud(cloud2, "cloud2")
    p1, p2 = _pose(pose1, "pose1"), _pose(pose2, "pose2")
    if p1.shape != p2.shape:
        raise ValueError(f"pose1 has {p1.size} joints but pose2 has {p2.size}")
    moved = moved_joints(p1, p2)
    n = moved.size if moving else p1.size
    if n > max_joints:
        kind = "joints moving at once" if moving else "joints"
        raise ValueError(f"{taker} takes at most {max_joints} {kind}, got {n}")
    if not moved.size:
        raise ValueError("pose1 equals pose2: the two frames must be taken at different part poses")
    given = [False] * p1.size if prismatic is None else list(np.asarray(prismatic, object).reshape(-1))
    if len(given) != p1.size:
        raise ValueError(f"prismatic has {len(given)} entries for {p1.size} joints")
    if any(
        t is not None and not (isinstance(t, (bool, int, np.bool_, np.integer)) and t in (0, 1))
        for t in given
    ):
        raise ValueError("prismatic entries must be True (metres), False (radians) or None (not given)")
    typed = np.array([t is not None for t in given], bool)
    prism = np.array([bool(t) for t in given], bool)
    (lo1, hi1), (lo2, hi2) = (c1.min(0), c1.max(0)), (c2.min(0), c2.max(0))
    e1, e2 = float((hi1 - lo1).max()), float((hi2 - lo2).max())
    if max(e1, e2) > MAX_EXTENT_RATIO * max(min(e1, e2), 1e-9):
        raise ValueError(
            f"the clouds' extents ({e1:.3g} m and {e2:.3g} m) differ by more than {MAX_EXTENT_RATIO:g} "
            "times: the two frames do not show one object"
        )
    if overlap:
        check_overlap(c1, c2)
    return c1, p1, c2, p2, prism, typed


def check_overlap(c1: np.ndarray, c2: np.ndarray) -> None:
    """ValueError unless the two clouds' bounding boxes overlap (in the first cloud's frame)."""
    if (np.maximum(c1.min(0), c2.min(0)) > np.minimum(c1.max(0), c2.max(0))).any():
        raise ValueError(
            "the two clouds do not overlap in space: the frames do not show one object from one sensor frame"
        )


def check_viewpoint(viewpoint, name: str) -> np.ndarray | None:
    """A frame's sensor position in its cloud's frame as a 3-vector, or None (unknown)."""
    if viewpoint is None:
        return None
    v = np.asarray(viewpoint, float).reshape(-1)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"{name} must be the sensor's position (3 finite numbers) or None (unknown)")
    return v


def check_reach(clouds: np.ndarray, cloud1: np.ndarray) -> np.ndarray:
    """clouds (Q, N, 3) if finite and within MAX_REACH sizes of cloud1's centre; ValueError otherwise."""
    if not np.isfinite(clouds).all():
        raise ValueError("the prediction is not finite; refused")
    lo, hi = cloud1.min(0), cloud1.max(0)
    size = max(float(np.linalg.norm(hi - lo)), 1e-9)
    far = float(np.linalg.norm(clouds - (lo + hi) / 2, axis=-1).max())
    if far > MAX_REACH * size:
        raise ValueError(
            f"the prediction puts points {far:.3g} m from the observed object, more than {MAX_REACH:g} times "
            f"its size ({size:.3g} m): the pose lies too far outside the observed ones; refused"
        )
    return clouds


class Predictor:
    def __init__(
        self,
        model: PartMotionModel,
        checkpoint: dict | None = None,
        device: str = "cpu",
        refine: RefineConfig | None = None,
        camera: CameraConfig = FREE_CAMERA,
    ):
        self.model = model.eval().to(device)
        self.device = device
        self.checkpoint = checkpoint or {}
        self.refine = refine  # None: predict with the trained decoder (partmotion_core.fit.refine)
        self.camera = camera

    @classmethod
    def load(
        cls,
        path: str | Path | None = None,
        device: str = "cpu",
        refine: RefineConfig | None = None,
        camera: CameraConfig = FREE_CAMERA,
    ) -> Predictor:
        """Load a checkpoint (default: the one shipped with the package). device: cpu, cuda or auto.
        refine: fit a copy of the decoder to each encoded pair's second frame (see fit/refine.py).
        camera: whether the sensor may have moved between the frames (fit/registration.py)."""
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
            raise ValueError(f"device must be 'cpu', 'cuda' or 'auto', got '{device}'")
        if device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError("device 'cuda' was asked for but CUDA is not available")
        model, ckpt = load_checkpoint(path or DEFAULT_CHECKPOINT, device)
        return cls(model, ckpt, device, refine, camera)

    @property
    def max_joints(self) -> int:
        return self.model.cfg.n_joints

    def _pad(self, pose: np.ndarray) -> torch.Tensor:
        out = torch.zeros(self.max_joints, dtype=torch.float32)
        out[: len(pose)] = torch.as_tensor(pose, dtype=torch.float32)
        return out.to(self.device)

    def _resample(self, cloud: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        n = self.model.cfg.points
        idx = rng.permutation(len(cloud))[:n] if len(cloud) >= n else rng.integers(0, len(cloud), n)
        return cloud[idx]

    @torch.no_grad()
    def encode(
        self,
        cloud1,
        pose1,
        cloud2,
        pose2,
        prismatic: Sequence[bool] | None = None,
        seed: int = 0,
        viewpoint1=None,
        viewpoint2=None,
        camera_motion=None,
    ) -> PairState:
        """Encode the two observed frames once. prismatic[j] marks joints measured in metres.
        viewpoint1, viewpoint2: each frame's sensor position, checked; the grid encoder sees the
        clouds alone (the fits use them: HybridPredictor). camera_motion: a guess (4, 4, frame 2 ->
        frame 1) of how the sensor moved, refined; with the camera "auto" the frames are registered
        in any case, and the encoder sees cloud2 in cloud1's frame (state.camera says how)."""
        views = check_viewpoint(viewpoint1, "viewpoint1"), check_viewpoint(viewpoint2, "viewpoint2")
        c1, p1, c2, p2, prism, typed = check_pair(
            cloud1,
            pose1,
            cloud2,
            pose2,
            prismatic,
            self.max_joints,
            "the model",
            moving=False,
            overlap=self.camera.mode == "still",
        )
        if not typed.all():
            raise ValueError(
                "the model method needs every joint's type (prismatic True or False); the fits "
                "(hybrid, screw-fit) find a type not given"
            )
        pts, camera = registered(FitPoints(c1, c2, seed, *views), self.camera, camera_motion)
        state = self._encode(c1, p1, pts.cloud2, p2, prism, seed)
        state.camera = camera
        return state

    @torch.no_grad()
    def _encode(self, c1, p1, c2, p2, prism, seed: int) -> PairState:
        """encode on validated arrays (the hybrid tells the model a subset of the joints)."""
        center, scale = canonical_frame(c1, c2)
        if scale <= 0:
            raise ValueError("the clouds have zero extent")
        unit = np.where(prism, scale, 1.0)
        rng = np.random.default_rng(seed)

        def canon(x):
            return torch.as_tensor((x - center) / scale, dtype=torch.float32, device=self.device).unsqueeze(0)

        mask = torch.zeros(self.max_joints, dtype=torch.bool, device=self.device)
        mask[: p1.size] = True
        x1 = canon(c1)
        enc = self.model.encode(
            canon(self._resample(c1, rng)),
            self._pad(p1 / unit)[None],
            canon(self._resample(c2, rng)),
            self._pad(p2 / unit)[None],
            mask[None],
        )
        features = torch.cat([self.model.query(enc, chunk) for chunk in x1.split(_CHUNK, dim=1)], dim=1)
        decoder = (
            None
            if self.refine is None
            else refine_decoder(self.model, enc, features, x1, canon(c2), self.refine, seed)
        )
        return PairState(enc, c1, center, scale, p1, p2, unit, prism, features, decoder)

    @torch.no_grad()
    def predict(self, state: PairState, poses, points=None) -> np.ndarray:
        """cloud1 moved to each target pose: (Q, N1, 3) in the input frame. With points (M, 3), those
        points instead: the decoded motion is defined anywhere in space, not only on cloud1 (the
        motion field figure draws it on a lattice)."""
        q = check_poses(state.n_joints, poses)
        targets = torch.stack([self._pad(row / state.unit) for row in q])
        x = torch.as_tensor(
            (_cloud(points, "points", 1) if points is not None else state.cloud1) - state.center,
            dtype=torch.float32,
            device=self.device,
        ) / float(state.scale)
        features = (
            state.features
            if points is None
            else torch.cat([self.model.query(state.encoding, c[None]) for c in x.split(_CHUNK)], dim=1)
        )
        out = np.empty((len(q), len(x), 3))
        step = max(1024, _CHUNK // len(q))  # all poses of a chunk in one pass
        for start in range(0, len(x), step):
            rot, t = self.model.transforms_from_features(
                state.encoding, features[:, start : start + step], targets, state.decoder
            )
            moved = move(rot, t, x[start : start + step])
            out[:, start : start + step] = moved.double().cpu().numpy() * state.scale + state.center
        return check_reach(out, state.cloud1)

    @torch.no_grad()
    def decoded_screws(self, state: PairState) -> np.ndarray:
        """The screw decoder's output at every point of cloud1, (N1, J, 9): rotation rate w, pivot c
        (input frame) and slide rate v per unit of φ (rad per rad, m per m)."""
        decoder = state.decoder or self.model.decoder
        y = decoder.screw(state.features)[0, :, : state.n_joints].double().cpu().numpy()
        y[..., 3:6] = y[..., 3:6] * state.scale + state.center
        return y

    def articulation(self, state: PairState) -> list[EstimatedJoint]:
        """The joints the decoded screws show, with no fit (residual NaN): per moved joint, the
        points whose rate is large are its part, their sign-aligned mean rate its axis, their
        pivots' median its pivot and their median rate its rate (guesses_from_decoded_screws). A
        point two joints claim goes to the one whose rate is the larger share of its part's."""
        y = self.decoded_screws(state)
        moved = moved_joints(state.pose1, state.pose2)
        guesses = guesses_from_decoded_screws(state.cloud1, y, moved, state.prismatic)
        claim = np.zeros((len(guesses) + 1, len(state.cloud1)))
        for k, g in enumerate(guesses):
            rates = y[:, g.joint, 6:9] if g.type == PRISMATIC else y[:, g.joint, :3]
            claim[k + 1] = (
                np.where(g.mask, np.linalg.norm(rates, axis=1) / g.scale, 0.0) if g.mask is not None else 0.0
            )
        labels = np.array([0] + [g.joint + 1 for g in guesses])[claim.argmax(0)]  # no claim: 0, static
        return [
            estimated_joint(state.cloud1, labels, g.joint, g.type, g.axis, g.pivot, g.scale) for g in guesses
        ]


FIT_POINTS = 2048  # points of each cloud the articulation fit works on (work per pair is bounded)
MAX_JOINTS = 6  # joints a pair may have for the fits, by default (load_predictor's max_joints)
JOINT_BOUND = (1, 16)  # the range max_joints may be set in


@dataclass
class FitPoints:
    """The points of each cloud the articulation fit works on (at most FIT_POINTS, by seed) and
    their Clouds, built once for every fit of the pair and the hybrid's judge."""

    cloud1: np.ndarray
    cloud2: np.ndarray
    seed: int
    viewpoint1: np.ndarray | None = None  # each frame's sensor, in the clouds' frame (None: unknown)
    viewpoint2: np.ndarray | None = None

    def __post_init__(self):
        rng = np.random.default_rng(self.seed)
        self.i1 = np.sort(rng.permutation(len(self.cloud1))[:FIT_POINTS])
        self.i2 = np.sort(rng.permutation(len(self.cloud2))[:FIT_POINTS])

    @cached_property
    def clouds(self) -> tuple[Cloud, Cloud]:
        return Cloud(self.cloud1[self.i1], self.viewpoint1), Cloud(self.cloud2[self.i2], self.viewpoint2)

    def moved(self, camera: CameraMotion) -> FitPoints:
        """These points with cloud2 (and its sensor) brought into cloud1's frame by camera."""
        rot, t = camera.rotation, camera.translation
        out = FitPoints(
            self.cloud1,
            self.cloud2 @ rot.T + t,
            self.seed,
            self.viewpoint1,
            None if self.viewpoint2 is None else rot @ self.viewpoint2 + t,
        )
        out.clouds = (self.clouds[0], Cloud(out.cloud2[out.i2], out.viewpoint2))  # cloud1's stays
        return out


def registered(pts: FitPoints, cfg: CameraConfig, camera_motion=None) -> tuple[FitPoints, CameraMotion]:
    """The pair's points with cloud2 in cloud1's frame, and how the sensor moved (register_pair;
    camera_motion: the caller's guess, checked); ValueError where the frames share no static
    body, the sensor moved beyond cfg's bound or the registered clouds do not overlap."""
    guess = check_camera_motion(camera_motion)
    if cfg.mode == "still":  # one sensor frame: nothing registered, no clouds built for it
        if guess is not None:
            raise ValueError("camera_motion was given but the camera is 'still': give one or the other")
        camera = STILL
    else:
        camera = register_pair(*pts.clouds, cfg, guess)
    if camera.moved:
        pts = pts.moved(camera)
    check_overlap(pts.cloud1, pts.cloud2)
    return pts, camera


@dataclass
class FitState:
    """A frame pair whose joints were fitted (partmotion_core.fit.articulation): the fitted joints and
    the part label of every point of cloud1 (0 static, j + 1 moved by joint j)."""

    articulation: Articulation
    cloud1: np.ndarray
    labels: np.ndarray
    pose1: np.ndarray
    pose2: np.ndarray
    camera: CameraMotion = STILL  # how the sensor moved between the frames (frame 2 -> frame 1)

    @property
    def n_joints(self) -> int:
        return len(self.pose1)


class _FitPredictor:
    """What the two fit methods share: the articulation fit of a pair from their initial guesses,
    and predictions as the fitted rigid motion of each part. time_budget: seconds the fit may take
    (past it, it stops with the best motion so far and says so in its notes); None: no bound.
    max_joints: the most joints a pair may have (work per pair is bounded). camera: whether the
    sensor may have moved between the frames (fit/registration.py)."""

    def __init__(
        self,
        units_known: bool = True,
        time_budget: float | None = None,
        pose_sigma: float = 0.0,
        max_joints: int = MAX_JOINTS,
        camera: CameraConfig = FREE_CAMERA,
    ):
        self.units_known = units_known
        self.time_budget = time_budget
        self.pose_sigma = pose_sigma
        self.max_joints = max_joints
        self.camera = camera

    def encode(
        self,
        cloud1,
        pose1,
        cloud2,
        pose2,
        prismatic: Sequence[bool | None] | None = None,
        seed: int = 0,
        viewpoint1=None,
        viewpoint2=None,
        camera_motion=None,
    ) -> FitState:
        """The joints fitted between the two frames (FitState). prismatic[j]: True for metres,
        False for radians, None where the type is not given (the fit finds it). viewpoint1,
        viewpoint2: each frame's sensor position in its cloud's frame (the origin for a cloud in
        its camera's frame); with them a single view's hidden surfaces are unknown to the fit, not
        moved. None: unknown, every surface taken as seen. camera_motion: a guess (4, 4, frame 2 ->
        frame 1) of how the sensor moved (from tf or odometry), refined by the registration. With
        the camera "auto" the frames are registered in any case; the joints and predictions are in
        cloud1's frame, and state.camera says how the sensor moved and how well the static body
        agrees with it."""
        c1, p1, c2, p2, prism, typed = check_pair(
            cloud1, pose1, cloud2, pose2, prismatic, self.max_joints, overlap=self.camera.mode == "still"
        )
        views = check_viewpoint(viewpoint1, "viewpoint1"), check_viewpoint(viewpoint2, "viewpoint2")
        pts, camera = registered(FitPoints(c1, c2, seed, *views), self.camera, camera_motion)
        state = self._encode(c1, p1, pts.cloud2, p2, prism, typed, pts, seed)
        state.camera = camera
        if camera.rival is not None:  # still or moved by about a spacing: the pair loss judges
            moved = pts.moved(camera.rival)
            rival = self._encode(c1, p1, moved.cloud2, p2, prism, typed, moved, seed)
            rival.camera = camera.rival
            if clearly_lower(rival.articulation.loss, state.articulation.loss):
                return rival
        return state

    def _fit(self, pts: FitPoints, p1: np.ndarray, p2: np.ndarray, guesses_of) -> FitState:
        """The articulation fit on pts, started from guesses_of(indices into cloud1, into cloud2),
        then every point of cloud1 labelled like its nearest fitted point."""
        c1, i1, i2 = pts.cloud1, pts.i1, pts.i2
        guesses = []
        try:
            guesses = guesses_of(i1, i2)
            if self.units_known:
                guesses = with_known_units(guesses)
            art = fit_articulation(
                pts.clouds[0],
                p1,
                pts.clouds[1],
                p2,
                guesses,
                free_scale=not self.units_known,
                time_budget=self.time_budget,
                pose_sigma=self.pose_sigma,
            )
        except (
            Exception
        ) as e:  # the pair passed check_pair: a failure inside the fit is ours, not the caller's
            art = fallback_articulation(p1, p2, guesses, len(i1), type(e).__name__)
        labels = art.labels if len(i1) == len(c1) else art.labels[cKDTree(c1[i1]).query(c1)[1]]
        return FitState(art, c1, labels, p1, p2)

    def _classical_guesses(self, c1, p1, c2, p2, prism, typed, joints) -> list[InitialGuess]:
        """Starts for `joints` from the classical axis search (the other joints held in it); a
        joint whose type is not given gets a start of each type from its rigid motion."""
        held = np.where(np.isin(np.arange(len(p1)), joints), p2, p1)
        fit = fit_screws(c1, p1, c2, held, prism & typed, self.units_known)

        def kinds(j) -> tuple[bool, ...]:  # prismatic or not, each a start
            return (bool(prism[j]),) if typed[j] else (False, True)

        out = [
            guess_from_rigid(j, prismatic, rot, t, float(p2[j] - p1[j]), fit.part == k)
            for k, (j, rot, t) in enumerate(fit.motions)
            for prismatic in kinds(j)
        ]
        for j in np.setdiff1d(joints, [j for j, _, _ in fit.motions]):  # the search found nothing:
            for prismatic in kinds(j):  # a neutral start
                kind = PRISMATIC if prismatic else REVOLUTE
                out.append(InitialGuess(int(j), kind, np.array([0.0, 0.0, 1.0]), c1.mean(0)))
        return out

    def predict(self, state: FitState, poses) -> np.ndarray:
        """cloud1 moved to each target pose: (Q, N1, 3) in the input frame."""
        return check_reach(
            state.articulation.predict(state.cloud1, check_poses(state.n_joints, poses), state.labels),
            state.cloud1,
        )

    def articulation(self, state: FitState) -> list[EstimatedJoint]:
        """The fitted joints, in joint order, with the part labels of every point of cloud1."""
        return [
            estimated_joint(
                state.cloud1,
                state.labels,
                jm.joint,
                jm.type,
                jm.axis,
                jm.pivot,
                jm.rate,
                jm.residual,
                jm.fallback,
                jm.parent,
                jm.type_margin,
            )
            for jm in sorted(state.articulation.joints, key=lambda jm: jm.joint)
        ]


class HybridPredictor(_FitPredictor):
    """The grid encoder's decoded screws as the initial guess, the articulation fit as the finish.

    units_known: joints in radians and metres, so each joint moves by exactly Δφ; otherwise (φ as
    a fraction of the range, say) the fit also finds the motion per unit of φ. The model is told
    the joints that moved, as the node and the one-joint datasets tell it (a joint held still
    changes nothing), and at most its own number: with more, the ones that moved most, and the
    classical axis search starts the rest."""

    def __init__(
        self,
        model: Predictor,
        units_known: bool = True,
        time_budget: float | None = None,
        pose_sigma: float = 0.0,
        max_joints: int = MAX_JOINTS,
        camera: CameraConfig = FREE_CAMERA,
    ):
        super().__init__(units_known, time_budget, pose_sigma, max_joints, camera)
        self.model = model

    def _encode(self, c1, p1, c2, p2, prism, typed, pts: FitPoints, seed: int) -> FitState:
        """encode on the checked pair: the model's decoded screws as the starts."""
        delta, moved = np.abs(p2 - p1), moved_joints(p1, p2)
        told = np.sort(moved[np.argsort(-delta[moved], kind="stable")][: self.model.max_joints])
        state = self.model._encode(c1, p1[told], c2, p2[told], prism[told], seed)
        y = np.zeros((len(c1), len(p1), 9))
        y[:, told] = self.model.decoded_screws(state)
        learned, rest = np.intersect1d(moved, told), np.setdiff1d(moved, told)

        def guesses_of(i1, i2):
            # a joint whose type is not given gets a revolute start, then a prismatic one
            out = guesses_from_decoded_screws(c1[i1], y[i1], learned, prism & typed)
            untyped = learned[~typed[learned]]
            out += guesses_from_decoded_screws(c1[i1], y[i1], untyped, np.ones(len(p1), bool))
            if rest.size:
                out += self._classical_guesses(c1[i1], p1, c2[i2], p2, prism, typed, rest)
            return out

        def searched(i1, i2):
            return self._classical_guesses(c1[i1], p1, c2[i2], p2, prism, typed, moved)

        fit = self._fit(pts, p1, p2, guesses_of)
        # the start judged: where the decoded motion explains the pair clearly worse than staying
        # put, the classical search's start is fitted too and the lower pair loss wins
        if self._learned_holds(state, pts):
            return fit
        other = self._fit(pts, p1, p2, searched)
        if clearly_lower(other.articulation.loss, fit.articulation.loss):
            other.articulation.notes.append(
                "the learned start explained the pair worse than the classical search's: the search's won"
            )
            return other
        return fit

    def _learned_holds(self, state: PairState, pts: FitPoints) -> bool:
        """The decoded motion carries I1 onto I2 (the fit's points of each) not clearly worse than
        staying put does."""
        try:
            moved1 = self.model.predict(state, state.pose2[None])[0][pts.i1]
        except ValueError:  # it throws points beyond any joint's reach
            return False
        return not worse_than_staying(pts.clouds[0], moved1, pts.clouds[1])


class ScrewFitPredictor(_FitPredictor):
    """The classical screw fit (partmotion_core.fit.screw_fit: an axis search, no learning) as the
    initial guess, the articulation fit as the finish, behind the Predictor's encode/predict API.

    No checkpoint. units_known: revolute joints in radians (the search tries hinges at the angle
    Δφ gives) and prismatic ones in metres; otherwise angles are searched and rates fitted."""

    def _encode(self, c1, p1, c2, p2, prism, typed, pts: FitPoints, seed: int) -> FitState:
        """encode on the checked pair: the classical search's starts."""
        moved = moved_joints(p1, p2)

        def guesses_of(i1, i2):
            return self._classical_guesses(c1[i1], p1, c2[i2], p2, prism, typed, moved)

        return self._fit(pts, p1, p2, guesses_of)


METHODS = ("hybrid", "screw-fit", "model")
# hybrid: the lowest moving-part error of the three in every measured condition but clutter, at a
# fraction of the screw fit's time (docs/results.md, "Why the default is hybrid").
DEFAULT_METHOD = "hybrid"
MAX_POSE_SIGMA = 1.0  # rad or m: noisier readings than this say nothing of the motion
AnyPredictor = Predictor | HybridPredictor | ScrewFitPredictor


def load_predictor(
    method: str = DEFAULT_METHOD,
    checkpoint: str | Path | None = None,
    device: str = "cpu",
    refine: RefineConfig | None = None,
    units_known: bool = True,
    time_budget: float | None = None,
    pose_sigma: float = 0.0,
    max_joints: int = MAX_JOINTS,
    camera: CameraConfig = FREE_CAMERA,
) -> AnyPredictor:
    """Any method behind the same encode/predict calls.

    hybrid: the learned model's decoded screws, finished by the articulation fit (the default);
    screw-fit: the classical axis search, finished by the same fit (no learning, no checkpoint);
    model: the paper's learned model alone (refine: its opt-in test-time refinement).
    checkpoint: the model's (default: the shipped one). units_known: joints in radians and
    metres, so the fits move each joint by exactly its Δφ; otherwise they fit the rate too.
    time_budget: seconds the articulation fit may take per pair (the fits; the screw fit's axis
    search before it is not bounded). pose_sigma: the noise of the told joint positions (standard
    deviation, radians or metres; the fits, units known): above 0 the fits take each joint's motion
    between the frames from the frames, pulled towards Δφ by that noise, instead of exactly Δφ;
    at most MAX_POSE_SIGMA. max_joints: the most joints a pair may have for the fits, in
    JOINT_BOUND (the model alone takes its own number, 3 for the shipped one). camera: whether
    the sensor may have moved between the frames and by how much at most (CameraConfig: "auto"
    registers the static body, "still" takes the frames as one sensor frame)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got '{method}'")
    if refine is not None and method != "model":
        raise ValueError("test-time refinement belongs to the model method; the fits do not use it")
    if time_budget is not None and (method == "model" or not time_budget > 0):
        raise ValueError(
            "time_budget bounds the articulation fit: a positive number of seconds, for hybrid or screw-fit"
        )
    if not 0.0 <= pose_sigma <= MAX_POSE_SIGMA:  # also refuses NaN
        raise ValueError(f"pose_sigma must lie in 0 to {MAX_POSE_SIGMA} (rad or m), got {pose_sigma}")
    if pose_sigma > 0 and (method == "model" or not units_known):
        raise ValueError("pose_sigma is for the fits (hybrid, screw-fit) with the joints' units known")
    if not (isinstance(max_joints, (int, np.integer)) and JOINT_BOUND[0] <= max_joints <= JOINT_BOUND[1]):
        raise ValueError(
            f"max_joints must be a whole number in {JOINT_BOUND[0]} to {JOINT_BOUND[1]}, got {max_joints}"
        )
    if method == "screw-fit":
        if checkpoint is not None:
            raise ValueError("the screw fit takes no checkpoint")
        return ScrewFitPredictor(units_known, time_budget, pose_sigma, max_joints, camera)
    model = Predictor.load(checkpoint, device, refine, camera)
    if method == "model":
        return model
    return HybridPredictor(model, units_known, time_budget, pose_sigma, max_joints, camera)
