"""The Method every predictor is: encode a pair once (its checks, the sensors' positions and the
registration shared here, the method's own work after them), predict cloud1 at any poses, and
the joints it found."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from partmotion_core.fit.joints import EstimatedJoint
from partmotion_core.fit.registration import CameraConfig, CameraMotion
from partmotion_core.predictor.checks import CheckedPair, check_viewpoint
from partmotion_core.predictor.points import FitPoints, registered

if TYPE_CHECKING:  # the states are the methods' own (their modules import this one)
    from partmotion_core.predictor.fits import FitState
    from partmotion_core.predictor.learned import PairState


class Method(ABC):
    """What every method load_predictor gives offers. encode does what they share before their
    own work: the pair checked (each method's own check_pair call: _check), each frame's sensor
    position checked, and cloud2 brought into cloud1's frame by the camera's motion (registered);
    then the method's encode of the pair in one frame (_encode_registered)."""

    camera: CameraConfig
    max_joints: int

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
    ) -> PairState | FitState:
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
    def _encode_registered(
        self, pair: CheckedPair, pts: FitPoints, camera: CameraMotion, seed: int
    ) -> PairState | FitState:
        """The method's encode of the checked pair, cloud2 in cloud1's frame (pts: the fits' points
        of it; camera: how the sensor moved)."""

    @abstractmethod
    def predict(self, state, poses) -> np.ndarray:
        """cloud1 of the encoded pair at each of the poses: (Q, N1, 3)."""

    @abstractmethod
    def articulation(self, state) -> list[EstimatedJoint]:
        """The joints found, one per moving joint."""
