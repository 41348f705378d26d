"""The default method among clutter: static surfaces around the object stay static, and a learned
start worse than staying put gives way to the classical search's; the clutter checkpoint alone."""

import numpy as np
import torch

from partmotion_core.data.observe import ObservationConfig
from partmotion_core.data.procedural import make_object
from partmotion_core.data.samples import SampleConfig, make_sample
from partmotion_core.fit.judge import worse_than_staying
from partmotion_core.metrics import axis_error_deg
from partmotion_core.model import PartMotionModel
from partmotion_core.predictor import HybridPredictor, Predictor, load_predictor


def test_a_door_before_a_wall_and_on_a_floor_leaves_them_static():
    cfg = SampleConfig(ObservationConfig(points=1024, clutter=("floor", "wall")), move="one")
    s = make_sample(make_object("door", 2), cfg, np.random.default_rng(1))
    p = load_predictor("hybrid")
    state = p.encode(s.points1, s.pose1, s.points2, s.pose2, s.joint_type.astype(bool))
    pred = p.predict(state, s.pose3[None])[0]
    around = s.clutter1 & (s.labels1 == -1)
    assert around.sum() > 250
    assert (state.labels[around] == 0).mean() >= 0.99  # labelled static
    # nothing static moved: under 1 % of the pair's extent (the canonical unit)
    assert np.linalg.norm(pred - s.points1, axis=1)[around].mean() < 0.01
    moving = s.labels1 == 0
    err = np.linalg.norm(pred - s.target1, axis=1)[moving].mean()
    assert err < 0.3 * np.linalg.norm(s.target1 - s.points1, axis=1)[moving].mean()


def test_a_learned_start_worse_than_staying_gives_way_to_the_search(tiny):
    """A model whose decoded motion turns everything about a horizontal hinge explains a door
    among clutter worse than doing nothing (and its fit alone ends at 5× the search's loss): the
    hybrid fits the classical search's start too and answers with the search's fit."""
    cfg = SampleConfig(ObservationConfig(points=1024, clutter=("floor", "wall", "box")), move="one")
    s = make_sample(make_object("door", 1), cfg, np.random.default_rng(1))
    args = (s.points1, s.pose1, s.points2, s.pose2, s.joint_type.astype(bool))
    model = Predictor(PartMotionModel(tiny))
    with torch.no_grad():  # every point: rate 1 about +x through (0, 0, 0.3), canonical frame
        model.model.decoder.net[-1].bias[:9] = torch.tensor([1.0, 0, 0, 0, 0, 0.3, 0, 0, 0])
    learned = model.predict(model.encode(*args), s.pose2[None])[0]
    assert worse_than_staying(s.points1, learned, s.points2)
    state = HybridPredictor(model).encode(*args)
    searched = load_predictor("screw-fit").encode(*args)
    assert any("search's won" in note for note in state.articulation.notes)
    assert state.articulation.loss == searched.articulation.loss
    (joint,) = HybridPredictor(model).articulation(state)
    assert axis_error_deg(joint.axis, s.joint_axis[0]) < 3.0


def test_the_clutter_checkpoint_alone_moves_a_door_before_a_wall_and_leaves_the_wall():
    """checkpoints/clutter.pt, trained with clutter: the model alone, with no fit, moves a door
    among a floor and a wall closer to the truth than doing nothing, and the floor and the wall by
    under 1 % of the pair's extent. (The shipped checkpoint, trained without clutter, moves the door
    1.8× farther from the truth than doing nothing; measured here 0.23× and 0.09 %.)"""
    from partmotion_core.predictor import DEFAULT_CHECKPOINT

    cfg = SampleConfig(ObservationConfig(points=1024, clutter=("floor", "wall")), move="one")
    s = make_sample(make_object("door", 2), cfg, np.random.default_rng(1))
    p = load_predictor("model", DEFAULT_CHECKPOINT.with_name("clutter.pt"))
    pred = p.predict(p.encode(s.points1, s.pose1, s.points2, s.pose2), s.pose3[None])[0]
    around = s.clutter1 & (s.labels1 == -1)
    assert np.linalg.norm(pred - s.points1, axis=1)[around].mean() < 0.01
    moving = s.labels1 == 0
    err = np.linalg.norm(pred - s.target1, axis=1)[moving].mean()
    assert err < 0.5 * np.linalg.norm(s.target1 - s.points1, axis=1)[moving].mean()
