"""PartMotion core library (ROS-free): data generation, model, training, evaluation, Predictor."""
from .predictor import PairState, Predictor

__all__ = ["Predictor", "PairState"]
