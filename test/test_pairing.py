"""Frame pairing without ROS: nearest joint state within tolerance, the two-frame buffer, held
joints; the intake's bounds (workspace, points per cloud, plausible positions and stamps)."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from partmotion_ros.intake import PENDING_CLOUDS, CloudDropped, FrameIntake
from partmotion_ros.pairing import (
    Frame,
    JointPairer,
    TwoFrameBuffer,
    check_queries,
    held_joint_error,
    moved_joints,
)
from partmotion_ros.pointcloud2 import create_cloud

S = 1_000_000_000


def test_nearest_joint_state_within_tolerance_even_out_of_order():
    p = JointPairer(tolerance_s=0.05, history=4)
    for t, q in [(3, 0.3), (1, 0.1), (2, 0.2)]:  # out of order
        p.add_joint_state(t * S, ["b", "a"], [q, -q])
    assert p.joint_names == ["b", "a"]
    np.testing.assert_allclose(p.pose_at(2 * S + 40_000_000), [0.2, -0.2])
    assert p.pose_at(2 * S + 60_000_000) is None  # beyond the tolerance: not guessed
    for t in range(4, 8):
        p.add_joint_state(t * S, ["a", "b"], [-t / 10, t / 10])  # other order, same joints
    assert p.pose_at(1 * S) is None  # trimmed from the history
    np.testing.assert_allclose(p.pose_at(7 * S), [0.7, -0.7])


def test_selected_joints_and_bad_joint_states():
    p = JointPairer(0.1, joint_names=["hinge"])
    p.add_joint_state(0, ["other", "hinge"], [5.0, 0.4])
    np.testing.assert_allclose(p.pose_at(0), [0.4])
    with pytest.raises(ValueError, match="lacks joint"):
        p.add_joint_state(1, ["other"], [1.0])
    with pytest.raises(ValueError, match="positions"):
        p.add_joint_state(1, ["hinge"], [])
    with pytest.raises(ValueError, match="not finite"):
        p.add_joint_state(1, ["hinge"], [float("nan")])


def test_two_frame_buffer():
    b = TwoFrameBuffer(min_pose_delta=0.2)
    frame = lambda t, q, fid="cam": Frame(t, fid, np.zeros((64, 3)), np.array([q]))
    assert not b.offer(frame(0, 0.0)) and not b.ready
    assert not b.offer(frame(1, 0.1))  # too close to the reference
    assert b.offer(frame(2, 0.5)) and b.ready and b.second.stamp_ns == 2
    assert b.offer(frame(3, 0.7, "other")) and b.second.stamp_ns == 3 and b.frame_changes == 1
    with pytest.raises(ValueError, match="joint count"):
        b.offer(Frame(4, "cam", np.zeros((64, 3)), np.array([0.1, 0.2])))
    b.clear()
    assert b.reference is None and not b.ready


def test_joints_that_did_not_move_are_held():
    first = Frame(0, "cam", np.zeros((64, 3)), np.array([0.0, 1.0, 0.3]))
    second = Frame(1, "cam", np.zeros((64, 3)), np.array([0.5, 1.01, 0.3]))
    moved = moved_joints(first, second, 0.05)
    np.testing.assert_array_equal(moved, [True, False, False])
    names = ["door", "left", "right"]
    assert (
        held_joint_error(np.array([[0.9, 1.0, 0.3], [-0.2, 1.04, 0.26]]), first, moved, 0.05, names) is None
    )
    error = held_joint_error(np.array([[0.9, 1.0, 0.3], [0.9, 1.0, 0.4]]), first, moved, 0.05, names)
    assert "left, right did not move" in error and "[1.0, 0.3]" in error
    # the pair's own bound
    assert held_joint_error(np.array([[0.9, 1.0, 0.4]]), first, moved, 0.2, names) is None


def test_joint_states_naming_a_joint_twice_or_beyond_plausible_are_refused():
    p = JointPairer(0.1, max_position=100.0)
    with pytest.raises(ValueError, match="names door more than once"):
        p.add_joint_state(0, ["door", "door"], [0.1, 0.7])
    with pytest.raises(ValueError, match=r"position of door, 1e\+300, is beyond the plausible ±100"):
        p.add_joint_state(0, ["door"], [1e300])
    p.add_joint_state(0, ["door"], [99.0])
    np.testing.assert_allclose(p.pose_at(0), [99.0])


def test_intake_bounds_the_workspace_and_the_points_per_cloud():
    intake = FrameIntake(0.05, 0.05, max_points=500, max_range=5.0)
    state = JointState(name=["door"], position=[0.2])
    state.header.stamp = Time(sec=1)
    intake.joint_state(state)
    rng = np.random.default_rng(0)
    near, far = rng.random((1000, 3)) + [1.0, 0, 0], rng.random((100, 3)) + [1e6, 0, 0]
    _, points = intake.points(
        create_cloud(np.concatenate([near, far]).astype(np.float32), "camera", Time(sec=1))
    )
    assert len(points) == 500 and np.linalg.norm(points, axis=1).max() <= 5.0
    assert intake.counts["points_out_of_range"] == 100 and intake.counts["clouds_thinned"] == 1
    with pytest.raises(CloudDropped, match="within max_range 5 m"):
        intake.cloud(create_cloud(far.astype(np.float32), "camera", Time(sec=1)))
    with pytest.raises(CloudDropped, match="nanosec 4000000000 is not below one second"):
        intake.cloud(create_cloud(near.astype(np.float32), "camera", Time(sec=1, nanosec=4_000_000_000)))
    state.header.stamp = Time(sec=2, nanosec=4_000_000_000)
    with pytest.raises(ValueError, match="nanosec"):
        intake.joint_state(state)


def _state(t_ms: int, q: float) -> JointState:
    msg = JointState(name=["door"], position=[q])
    msg.header.stamp = Time(sec=t_ms // 1000, nanosec=(t_ms % 1000) * 1_000_000)
    return msg


def _cloud(t_ms: int):
    points = np.random.default_rng(t_ms).random((200, 3)).astype(np.float32)
    return create_cloud(points, "camera", Time(sec=t_ms // 1000, nanosec=(t_ms % 1000) * 1_000_000))


def test_a_cloud_that_comes_before_its_joint_state_waits_for_it():
    """30 Hz, each cloud before its own joint state: the previous state (33 ms, within the
    tolerance) must not be taken for it; the pair forms when the right one arrives."""
    intake = FrameIntake(0.05, 0.05)
    intake.joint_state(_state(1000, 0.1))
    assert intake.cloud(_cloud(1000)) is None
    assert intake.cloud(_cloud(1033)) is None  # its joint state is not here yet
    pair = intake.joint_state(_state(1033, 0.4))
    assert pair is not None and pair[1].stamp_ns == 1_033_000_000
    np.testing.assert_allclose(pair[1].pose, [0.4])  # not 0.1, the state 33 ms before it
    assert intake.counts["dropped_unsynced"] == 0


def test_waiting_clouds_are_bounded_and_flushed():
    intake = FrameIntake(0.05, 0.05)
    intake.joint_state(_state(1000, 0.1))
    for k in range(PENDING_CLOUDS + 3):  # the joint states stopped: the oldest are paired as they overflow
        intake.cloud(_cloud(1040 + 60 * k))
    assert intake.counts["dropped_unsynced"] == 3 - 1  # the one at 1040 ms had a state 40 ms before it
    assert intake.flush() is None and intake.counts["dropped_unsynced"] == PENDING_CLOUDS + 3 - 1
    intake.joint_state(_state(2000, 0.5))
    intake.cloud(_cloud(2100))
    intake.reset()  # a waiting cloud is no longer part of any pair
    assert intake.joint_state(_state(2100, 0.9)) is None and intake.pair is None


def test_queries_are_judged_on_the_moved_joints():
    """What the node and the replay share: extrapolation is flagged, and refused past the bound, on
    the joints that moved; a held joint flags nothing but must stay where it was."""
    first = Frame(0, "cam", np.zeros((64, 3)), np.array([0.2, 1.0]))
    second = Frame(1, "cam", np.zeros((64, 3)), np.array([0.6, 1.0]))
    moved = moved_joints(first, second, 0.05)
    # inside, extrapolated, held joint within the bound
    queries = np.array([[0.4, 1.0], [0.8, 1.0], [0.4, 1.03]])
    outside, refusal = check_queries(queries, first, second, moved, 0.05, ["a", "b"], 1.0)
    assert refusal is None and outside.tolist() == [False, True, False]
    _, refusal = check_queries(
        np.array([[0.4, 1.0], [1.2, 1.0]]), first, second, moved, 0.05, ["a", "b"], 1.0
    )
    assert refusal.startswith("query 1 lies farther outside")
    _, refusal = check_queries(np.array([[0.4, 1.3]]), first, second, moved, 0.05, ["a", "b"], 1.0)
    assert "b did not move" in refusal
