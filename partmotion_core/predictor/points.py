"""The points of a pair the fits work on, the pair brought into one frame where the camera moved
(the registration's answer applied), and the encode every method shares on the way there."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from partmotion_core.fit.geometry import Cloud
from partmotion_core.fit.registration import (
    STILL,
    CameraConfig,
    CameraMotion,
    check_camera_motion,
    register_pair,
)
from partmotion_core.predictor.checks import CheckedPair, check_overlap, check_viewpoint

FIT_POINTS = 2048  # points of each cloud the articulation fit works on (work per pair is bounded)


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
        first, _ = self.clouds
        out.clouds = (first, Cloud(out.cloud2[out.i2], out.viewpoint2))  # cloud1's stays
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


class PairEncoder(ABC):
    """What every method's encode does before its own work: the pair checked (its own check_pair
    call: _check), each frame's sensor position checked, and cloud2 brought into cloud1's frame by
    the camera's motion (registered); then the method's encode of the pair in one frame."""

    camera: CameraConfig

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
    ):
        """Encode the two observed frames once: each cloud (N, 3, any metric frame) with the joint
        positions it was taken at. prismatic[j]: True for metres, False for radians, None where
        the type is not given (the fits find it; the model alone refuses). viewpoint1,
        viewpoint2: each frame's sensor position in its cloud's frame (the origin for a cloud in
        its camera's frame); with them a single view's hidden surfaces are unknown to the fits,
        not moved. None: unknown, every surface taken as seen. camera_motion: a guess (4, 4, frame
        2 -> frame 1) of how the sensor moved (from tf or odometry), refined by the registration;
        with the camera "auto" the frames are registered in any case. The joints and predictions
        are in cloud1's frame, and state.camera says how the sensor moved and how well the static
        body agrees with it."""
        pair = self._check(cloud1, pose1, cloud2, pose2, prismatic)
        views = check_viewpoint(viewpoint1, "viewpoint1"), check_viewpoint(viewpoint2, "viewpoint2")
        pts, camera = registered(
            FitPoints(pair.cloud1, pair.cloud2, seed, *views), self.camera, camera_motion
        )
        return self._encode_registered(pair, pts, camera, seed)

    @abstractmethod
    def _check(self, cloud1, pose1, cloud2, pose2, prismatic) -> CheckedPair:
        """The pair as this method takes it (check_pair with its bounds), or ValueError."""

    @abstractmethod
    def _encode_registered(self, pair: CheckedPair, pts: FitPoints, camera: CameraMotion, seed: int):
        """The method's encode of the checked pair, cloud2 in cloud1's frame (pts: the fits' points
        of it; camera: how the sensor moved)."""
