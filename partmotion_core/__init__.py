"""PartMotion core library (ROS-free): data generation, model, training, evaluation, Predictor."""
from .predictor import PairState, Predictor
from .refine import RefineConfig

__all__ = ["Predictor", "PairState", "RefineConfig"]
