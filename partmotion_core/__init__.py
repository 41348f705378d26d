"""PartMotion core library (ROS-free): data generation, model, training, evaluation, Predictor."""
from .predictor import DEFAULT_METHOD, METHODS, PairState, Predictor, load_predictor
from .refine import RefineConfig

__all__ = ["DEFAULT_METHOD", "METHODS", "Predictor", "PairState", "RefineConfig", "load_predictor"]
