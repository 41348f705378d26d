"""The paper's learned model behind the Predictor API: encode a frame pair once into its grid,
predict cloud1 at any poses by the decoded motion, read the joints off the decoded screws."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from partmotion_core.checkpoint import load_checkpoint
from partmotion_core.fit.guesses import guesses_from_decoded_screws
from partmotion_core.fit.joints import PRISMATIC, EstimatedJoint, JointMotion, estimated_joint, moved_joints
from partmotion_core.fit.refine import RefineConfig, refine_decoder
from partmotion_core.fit.registration import FREE_CAMERA, STILL, CameraConfig, CameraMotion
from partmotion_core.model import Encoding, MotionDecoder, PartMotionModel, move
from partmotion_core.predictor.checks import (
    CheckedPair,
    check_cloud,
    check_pair,
    check_poses,
    check_reach,
)
from partmotion_core.predictor.method import Method
from partmotion_core.predictor.points import FitPoints
from partmotion_core.rigid import canonical_frame

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "default.pt"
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


class Predictor(Method):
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

    def _check(self, cloud1, pose1, cloud2, pose2, prismatic) -> CheckedPair:
        """The model takes every joint's type; the grid encoder sees the clouds alone (the
        viewpoints are checked, and used by the fits: HybridPredictor)."""
        pair = check_pair(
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
        if not pair.typed.all():
            raise ValueError(
                "the model method needs every joint's type (prismatic True or False); the fits "
                "(hybrid, screw-fit) find a type not given"
            )
        return pair

    def _encode_registered(
        self, pair: CheckedPair, pts: FitPoints, camera: CameraMotion, seed: int
    ) -> PairState:
        state = self.encode_checked(pair.with_cloud2(pts.cloud2), seed)
        state.camera = camera
        return state

    @torch.no_grad()
    def encode_checked(self, pair: CheckedPair, seed: int = 0) -> PairState:
        """encode on a checked pair whose clouds are in one frame (the hybrid tells the model a
        subset of the joints)."""
        c1, p1, c2, p2, prism = pair.cloud1, pair.pose1, pair.cloud2, pair.pose2, pair.prismatic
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
            (check_cloud(points, "points", 1) if points is not None else state.cloud1) - state.center,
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
        # the decoded screws' rate is the motion per unit of φ; nothing was fitted (residual NaN)
        motions = [JointMotion(g.joint, g.type, g.axis, g.pivot, rate=g.scale) for g in guesses]
        return [estimated_joint(state.cloud1, labels, m) for m in motions]
