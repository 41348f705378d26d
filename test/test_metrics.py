"""Metrics: EMD, Chamfer and part pose against brute force, the training's EMD loss, and the
metrics of the joints a method finds (sign-free axis angles, pivot-line distances, part IoU)."""

import itertools

import numpy as np
import pytest
import torch

from partmotion_core.fit.joints import EstimatedJoint
from partmotion_core.metrics import (
    articulation_metrics,
    axis_error_deg,
    chamfer,
    emd,
    emd_loss,
    huber,
    line_distance,
    part_iou,
    part_pose_error,
)
from partmotion_core.rigid import rotation_about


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


def brute_emd(a, b):
    return min(np.linalg.norm(a - b[list(p)], axis=1).mean() for p in itertools.permutations(range(len(b))))


def test_metrics_against_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b = rng.random((6, 3)), rng.random((6, 3))
        assert emd(a, b) == pytest.approx(brute_emd(a, b))
        d = np.linalg.norm(a[:, None] - b[None], axis=-1)
        assert chamfer(a, b) == pytest.approx((d.min(1).mean() + d.min(0).mean()) / 2)
    pts = rng.random((50, 3))
    axis = np.array([0.0, 0.6, 0.8])
    moved = pts @ rotation_about(axis, 0.5).T + [0.1, 0, 0]
    assert part_pose_error(pts, moved, False, axis, 0.5) == pytest.approx(0, abs=1e-5)
    assert part_pose_error(pts, moved, False, axis, 0.4) == pytest.approx(np.degrees(0.1), abs=1e-4)
    assert part_pose_error(pts, pts + axis * 0.2, True, axis, 0.25) == pytest.approx(0.05)


def test_emd_loss_uses_the_exact_matching():
    rng = np.random.default_rng(1)
    a, b = rng.random((1, 6, 3)), rng.random((1, 6, 3))
    w = torch.ones(1, 6)
    got = emd_loss(torch.tensor(a), torch.tensor(b), w, w)
    best = min(
        itertools.permutations(range(6)), key=lambda p: np.linalg.norm(a[0] - b[0][list(p)], axis=1).mean()
    )
    d = torch.tensor(np.linalg.norm(a[0] - b[0][list(best)], axis=1))
    assert float(got) == pytest.approx(float(huber(d).mean()))  # Huber of the exact EMD matching
    # the moving-part weight shifts the loss towards the weighted points' matched distances
    heavy = torch.tensor([[10.0, 1, 1, 1, 1, 1]])
    assert float(emd_loss(torch.tensor(a), torch.tensor(b), heavy, w)) != pytest.approx(float(got))
