"""The metrics of the joints a method finds: sign-free axis angles, pivot-line distances, part IoU."""

import numpy as np
import pytest

from partmotion_core.data.articulated import rotation_about
from partmotion_core.fit.articulation import EstimatedJoint
from partmotion_core.metrics import articulation_metrics, axis_error_deg, line_distance, part_iou


def test_an_axis_and_its_negative_are_one_joint():
    a = np.array([0.3, -0.5, 0.8])
    assert axis_error_deg(a, a) == pytest.approx(0.0, abs=1e-6)
    assert axis_error_deg(a, -a) == pytest.approx(0.0, abs=1e-6)
    assert axis_error_deg(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])) == pytest.approx(90.0)


def test_a_known_tilt_is_measured_as_that_tilt():
    z = np.array([0.0, 0, 1])
    tilted = rotation_about(np.array([1.0, 0, 0]), np.radians(10.0)) @ z
    assert axis_error_deg(tilted, z) == pytest.approx(10.0, abs=1e-9)
    assert axis_error_deg(-tilted, z) == pytest.approx(10.0, abs=1e-9)
    assert axis_error_deg(3 * tilted, z) == pytest.approx(10.0, abs=1e-9)  # lengths do not count


def test_line_distance_and_iou():
    z = np.array([0.0, 0, 1])
    assert line_distance(np.array([3.0, 4.0, 7.0]), np.zeros(3), z) == pytest.approx(5.0)
    a, b = np.array([1, 1, 0, 0], bool), np.array([0, 1, 1, 0], bool)
    assert part_iou(a, b) == pytest.approx(1 / 3)


def joint(k, axis, pivot, labels):
    return EstimatedJoint(
        k,
        "revolute",
        np.asarray(axis, float),
        np.asarray(pivot, float),
        1.0,
        0.1,
        int((labels == k + 1).sum()),
        1.0,
        False,
        labels,
    )


def test_articulation_metrics_score_found_missing_and_unseeable_joints():
    truth = np.r_[np.full(60, -1), np.zeros(40, int), np.ones(5, int), [-2]]  # joint 1: a 5-point latch
    axes, points = np.array([[0.0, 0, 1], [1.0, 0, 0]]), np.zeros((2, 3))
    found = np.r_[np.zeros(60, int), np.ones(30, int), np.zeros(10, int), np.zeros(5, int), [1]]
    tilted = rotation_about(np.array([1.0, 0, 0]), np.radians(10.0)) @ axes[0]
    m = articulation_metrics(
        [joint(0, -tilted, [0.03, 0.04, 0.5], found)],
        truth,
        np.array([0, 0]),
        axes,
        points,
        np.array([True, True]),
        min_points=30,
    )
    # the latch (5 points) is not scored; the door: 10° off, its pivot 0.05 from the line, IoU 30/40
    assert (
        m["axis"] == pytest.approx(10.0)
        and m["pivot"] == pytest.approx(0.05)
        and m["iou"] == pytest.approx(0.75)
    )
    assert np.isnan(m["slide"])
    # a joint the method does not give: the worst axis, no overlap
    m = articulation_metrics(
        [], truth, np.array([0, 0]), axes, points, np.array([True, False]), min_points=30
    )
    assert m["axis"] == 90.0 and m["iou"] == 0.0 and np.isnan(m["pivot"])
