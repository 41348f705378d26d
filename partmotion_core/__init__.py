"""PartMotion core library (ROS-free): data generation, model, training, evaluation, Predictor."""

from partmotion_core.fit.joints import EstimatedJoint
from partmotion_core.fit.refine import RefineConfig
from partmotion_core.fit.registration import CameraConfig, CameraMotion
from partmotion_core.predictor import DEFAULT_METHOD, METHODS, PairState, Predictor, load_predictor

__all__ = [
    "CameraConfig",
    "CameraMotion",
    "DEFAULT_METHOD",
    "METHODS",
    "EstimatedJoint",
    "Predictor",
    "PairState",
    "RefineConfig",
    "load_predictor",
]
