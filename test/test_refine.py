"""Test-time refinement of the decoder against the pair's own second frame."""

import numpy as np
import pytest
import torch

from partmotion_core import Predictor, RefineConfig
from partmotion_core.data.observe import ObservationConfig
from partmotion_core.data.procedural import make_object
from partmotion_core.data.samples import SampleConfig, make_sample
from partmotion_core.metrics import chamfer_loss


@pytest.fixture(scope="module")
def scissors():
    """Unseen scissors (training objects have seeds below 100 000), opened 0.5 rad between the frames."""
    obj = make_object("scissors", 900_001)
    return make_sample(
        obj,
        SampleConfig(ObservationConfig(points=1024)),
        np.random.default_rng(3),
        (np.array([0.1]), np.array([0.6]), np.array([0.9])),
    )


def test_refinement_fits_the_second_frame_on_a_copy(scissors):
    plain = Predictor.load()
    trained = {k: v.clone() for k, v in plain.model.decoder.state_dict().items()}
    refined = Predictor(plain.model, plain.checkpoint, refine=RefineConfig(steps=30))
    s = scissors
    args = (s.points1, s.pose1, s.points2, s.pose2)
    before, after = plain.encode(*args), refined.encode(*args)

    def at_pose2(state):
        return chamfer_loss(
            torch.as_tensor(plain.predict(state, s.pose2)[0]), torch.as_tensor(s.points2, dtype=torch.float64)
        )

    assert at_pose2(after) < 0.8 * at_pose2(before)
    moving = s.labels1 >= 0

    def epe(state):
        return np.linalg.norm(plain.predict(state, s.pose3)[0] - s.target1, axis=1)[moving].mean()

    assert epe(after) < epe(before)  # the fit to φ2 carries over to a pose it never saw
    # the shipped decoder is untouched, and a refined pair is reproducible
    for k, v in plain.model.decoder.state_dict().items():
        assert torch.equal(v, trained[k]), k
    np.testing.assert_array_equal(
        refined.predict(refined.encode(*args), s.pose3), refined.predict(after, s.pose3)
    )


def test_refinement_settings_are_checked():
    with pytest.raises(ValueError, match="at least 1 step"):
        RefineConfig(steps=0)
    with pytest.raises(ValueError, match="lr > 0"):
        RefineConfig(lr=0.0)
