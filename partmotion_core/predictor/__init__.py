"""The public Predictor API: encode a frame pair once, predict the object at any poses.
The package by job: checks.py (every input checked), points.py (the pair in one frame),
method.py (the Method every predictor is, and the encode they share), learned.py (the model),
fits.py (hybrid and screw-fit); here load_predictor.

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

from pathlib import Path

import numpy as np

from partmotion_core.fit.refine import RefineConfig
from partmotion_core.fit.registration import FREE_CAMERA, CameraConfig
from partmotion_core.predictor.checks import (
    MAX_EXTENT_RATIO,
    MAX_JOINT_POSITION,
    MAX_REACH,
    MIN_POINTS,
    CheckedPair,
    check_overlap,
    check_pair,
    check_poses,
    check_reach,
    check_viewpoint,
)
from partmotion_core.predictor.fits import (
    JOINT_BOUND,
    MAX_JOINTS,
    FitState,
    HybridPredictor,
    ScrewFitPredictor,
)
from partmotion_core.predictor.learned import DEFAULT_CHECKPOINT, PairState, Predictor
from partmotion_core.predictor.method import Method
from partmotion_core.predictor.points import FIT_POINTS, FitPoints, registered

__all__ = [
    "DEFAULT_CHECKPOINT",
    "DEFAULT_METHOD",
    "FIT_POINTS",
    "JOINT_BOUND",
    "MAX_EXTENT_RATIO",
    "MAX_JOINTS",
    "MAX_JOINT_POSITION",
    "MAX_POSE_SIGMA",
    "MAX_REACH",
    "METHODS",
    "MIN_POINTS",
    "CheckedPair",
    "FitPoints",
    "FitState",
    "HybridPredictor",
    "Method",
    "PairState",
    "Predictor",
    "ScrewFitPredictor",
    "check_overlap",
    "check_pair",
    "check_poses",
    "check_reach",
    "check_viewpoint",
    "load_predictor",
    "registered",
]


METHODS = ("hybrid", "screw-fit", "model")
# hybrid: the lowest moving-part error of the three in every measured condition but clutter, at a
# fraction of the screw fit's time (docs/results.md, "Why the default is hybrid").
DEFAULT_METHOD = "hybrid"
MAX_POSE_SIGMA = 1.0  # rad or m: noisier readings than this say nothing of the motion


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
) -> Method:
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
