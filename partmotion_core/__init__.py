"""PartMotion core library (ROS-free): data generation, model, training, evaluation, Predictor."""
from .articulation import EstimatedJoint
from .predictor import DEFAULT_METHOD, METHODS, PairState, Predictor, load_predictor
from .refine import RefineConfig

__all__ = ["DEFAULT_METHOD", "METHODS", "EstimatedJoint", "Predictor", "PairState", "RefineConfig", "load_predictor"]
