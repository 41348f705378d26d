"""A camera that moved between the two frames: the static body registered, the joint found in the
first cloud's frame; a still camera's answer left as it was; frames of two objects refused."""

import numpy as np
import pytest

from partmotion_core.fit.registration import CameraConfig
from partmotion_core.metrics import axis_error_deg
from partmotion_core.predictor import load_predictor
from partmotion_core.rigid import rotation_about, rotation_angle_deg


def _seen_from_moved_sensor(points: np.ndarray, rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    """points of frame 1 as a sensor moved by x1 = rot x2 + t sees them (its own frame)."""
    return (points - t) @ rot


def test_a_door_seen_from_a_sensor_moved_15_cm_and_10_degrees(observed_pair):
    pair = observed_pair("door", 3, 0.2, 1.1)
    c1, c2 = pair.clouds
    rot = rotation_about(np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0]), np.radians(10.0))
    t = 0.15 * np.array([1.0, -1.0, 0.5]) / 1.5
    p = load_predictor("hybrid")
    state = p.encode(c1, 0.2, _seen_from_moved_sensor(c2, rot, t), 1.1)
    camera = state.camera
    assert camera.source == "registered" and camera.agreement > 0.3  # the leaf is half the door
    assert rotation_angle_deg(camera.rotation, rot) < 0.5
    centre = c1.mean(0)  # the translation's error where the object is
    assert np.linalg.norm(camera.rotation @ centre + camera.translation - (rot @ centre + t)) < 0.01
    (joint,) = p.articulation(state)
    assert axis_error_deg(joint.axis, pair.axis) < 1.0
    # the same pair from a still sensor: found still, and the answer is the one without registering
    found = p.encode(c1, 0.2, c2, 1.1)
    told = load_predictor("hybrid", camera=CameraConfig("still")).encode(c1, 0.2, c2, 1.1)
    assert found.camera.source == "still" and not found.camera.moved
    np.testing.assert_array_equal(p.predict(found, [0.6]), p.predict(told, [0.6]))


def test_a_guess_of_the_camera_motion_is_refined(observed_pair):
    pair = observed_pair("microwave", 11, 0.2, 1.1, points=1024)
    c1, c2 = pair.clouds
    rot = rotation_about(np.array([0.0, 0.0, 1.0]), np.radians(12.0))
    t = np.array([0.1, 0.05, 0.0])
    guess = np.eye(4)  # off by 2 degrees and 3 cm, as odometry is
    guess[:3, :3] = rotation_about(np.array([0.0, 0.0, 1.0]), np.radians(14.0))
    guess[:3, 3] = t + [0.03, 0.0, 0.0]
    state = load_predictor("screw-fit").encode(
        c1, 0.2, _seen_from_moved_sensor(c2, rot, t), 1.1, camera_motion=guess
    )
    assert state.camera.source == "given"
    assert rotation_angle_deg(state.camera.rotation, rot) < 1.0  # the guess was 2 degrees off


def test_frames_of_two_objects_from_two_places_are_refused(observed_pair):
    door = observed_pair("door", 3, 0.2, 1.1).clouds[0]
    microwave = observed_pair("microwave", 11, 0.2, 1.1).clouds[1]
    with pytest.raises(ValueError, match="do not show one object") as refused:
        load_predictor("screw-fit").encode(door, 0.2, microwave, 1.1)
    assert str(refused.value).count(". ") == 0  # one sentence


def _corner(step: float = 0.02) -> np.ndarray:
    """A floor and two walls meeting at the origin, 0.6 m each way: every motion shows on them."""
    u, v = np.meshgrid(np.arange(0.0, 0.6, step), np.arange(0.0, 0.6, step))
    u, v, o = u.ravel(), v.ravel(), np.zeros(u.size)
    return np.concatenate([np.stack(a, 1) for a in ((u, v, o), (u, o, v), (o, u, v))])


def test_a_camera_motion_is_corrected_on_the_static_body_alone():
    """The second frame registered 1° and 5 mm off: corrected on the first frame's static body
    (a corner) while a large leaf that moved lies in the second frame; where the registration is
    right, nothing to correct."""
    from partmotion_core.fit.geometry import Cloud
    from partmotion_core.fit.registration import on_static_body

    body = _corner()
    u, v = np.meshgrid(np.arange(0.1, 0.5, 0.02), np.arange(0.1, 0.5, 0.02))
    leaf = np.stack([u.ravel(), 0.3 + 0.2 * u.ravel(), v.ravel()], 1)  # opened, away from the walls
    off = rotation_about(np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0), np.radians(1.0))
    second = np.concatenate([body, leaf]) @ off.T + np.array([0.005, 0.0, -0.003])
    delta = on_static_body(Cloud(body), Cloud(second))
    assert delta is not None
    rot, t = delta
    assert rotation_angle_deg(rot @ off, np.eye(3)) < 0.1  # the correction undoes the offset
    assert np.abs(second @ rot.T + t - np.concatenate([body, leaf])).max() < 0.004
    assert on_static_body(Cloud(body), Cloud(np.concatenate([body, leaf]))) is None
