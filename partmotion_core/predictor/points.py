"""The points of a pair the fits work on, and the pair brought into one frame where the camera
moved (the registration's answer applied)."""

from __future__ import annotations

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
from partmotion_core.predictor.checks import check_overlap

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
