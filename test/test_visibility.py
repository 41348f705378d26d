"""Visibility in the fits: what one frame's sensor could not see is unknown, not moved."""

import numpy as np
import pytest

from partmotion_core.fit.geometry import Cloud, staying_cost
from partmotion_core.fit.visibility import View


def _plane(z: float, half: float = 0.5, n: int = 40) -> np.ndarray:
    g = np.linspace(-half, half, n)
    x, y = np.meshgrid(g, g)
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], 1)


def test_a_view_hides_what_lies_behind_its_surface_and_nothing_else():
    wall = _plane(1.0)
    view = View(wall, np.zeros(3), gap=1.0 / 39, local=np.full(len(wall), 1.0 / 39))
    behind, before, beside = [0.1, 0.0, 1.5], [0.1, 0.0, 0.5], [2.0, 0.0, 1.5]
    assert view.hidden(np.array([behind, before, beside])).tolist() == [True, False, False]


def test_a_sparsely_sampled_surface_hides_what_lies_behind_it_between_its_points():
    # a wall seen densely on one half and at three times the spacing on the other (farther, or
    # at a slant): behind the sparse half, rays between its points are still the wall's
    plane = _plane(1.0, n=40)
    dense = plane[plane[:, 0] < 0]
    g = np.linspace(0.0, 0.5, 14)
    x, y = np.meshgrid(g, np.linspace(-0.5, 0.5, 27))
    sparse = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], 1)
    wall = Cloud(np.concatenate([dense, sparse]), np.zeros(3))
    cell = g[1] - g[0]  # the same along y
    between = np.array([[g[5] + cell / 2, -0.5 + 13.5 * cell, 1.0]])  # a cell's centre
    behind = 1.4 * between
    assert wall.view.hidden(behind).tolist() == [True]
    assert wall.view.hidden(0.6 * between).tolist() == [False]


def test_without_a_view_every_surface_counts_as_seen():
    a, b = Cloud(_plane(1.0)), Cloud(_plane(1.5))
    far = np.full(len(a.points), 0.5)
    assert not b.hidden(a).any()
    assert np.array_equal(staying_cost(a, b, far), far)
    # seen from the origin the nearer plane hides the farther one: its staying cost is capped
    a, b = Cloud(_plane(1.0), np.zeros(3)), Cloud(_plane(1.5), np.zeros(3))
    assert a.hidden(b).mean() > 0.9 and staying_cost(b, a, far).max() < 0.5


@pytest.fixture(scope="module")
def door_from_one_camera():
    """A procedural cabinet's door opened by 1.23 rad, seen from one fixed camera (1024 points):
    the second frame sees the cabinet's inside, which the closed door hid from the first."""
    from partmotion_core.data.observe import ObservationConfig
    from partmotion_core.data.procedural import make_object
    from partmotion_core.data.samples import SampleConfig, make_sample

    cfg = SampleConfig(ObservationConfig(points=1024, partial=True, fixed_camera=True), move="one")
    s = make_sample(make_object("cabinet", 5), cfg, np.random.default_rng(5))
    assert s.joint_type[0] == 0 and abs(s.pose2[0] - s.pose1[0]) > 1.0
    return s


def _fit(s, **viewpoints):
    from partmotion_core.predictor import load_predictor

    p = load_predictor("hybrid")
    state = p.encode(s.points1, s.pose1, s.points2, s.pose2, prismatic=[False], **viewpoints)
    joint = p.articulation(state)[0]
    true, found = s.labels1 == 0, joint.labels == 1
    iou = (true & found).sum() / (true | found).sum()
    angle = np.degrees(np.arccos(min(1.0, abs(float(joint.axis @ s.joint_axis[0])))))
    return iou, angle, found.sum() / true.sum()


def test_a_door_opened_in_front_of_a_static_inside_keeps_the_inside_static(door_from_one_camera):
    s = door_from_one_camera
    iou, angle, share = _fit(s, viewpoint1=s.viewpoint1, viewpoint2=s.viewpoint2)
    assert iou > 0.85 and angle < 2.0 and share < 1.15
    # not told where the camera was, the fit moves the inside with the door
    _, _, share = _fit(s)
    assert share > 1.3
