"""Frame pairing without ROS: nearest joint state within tolerance, the two-frame buffer, held
joints; the intake's bounds (workspace, points per cloud, plausible positions and stamps)."""
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from partmotion_ros.intake import CloudDropped, FrameIntake
from partmotion_ros.pairing import Frame, JointPairer, TwoFrameBuffer, held_joint_error, moved_joints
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
    frame = lambda t, q, fid="cam": Frame(t, fid, np.zeros((64, 3)), np.array([q]))  # noqa: E731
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
    assert held_joint_error(np.array([[0.9, 1.0, 0.3], [-0.2, 1.04, 0.26]]), first, moved, 0.05, names) is None
    error = held_joint_error(np.array([[0.9, 1.0, 0.3], [0.9, 1.0, 0.4]]), first, moved, 0.05, names)
    assert "left, right did not move" in error and "[1.0, 0.3]" in error
    assert held_joint_error(np.array([[0.9, 1.0, 0.4]]), first, moved, 0.2, names) is None  # the pair's own bound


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
    frame = intake.frame(create_cloud(np.concatenate([near, far]).astype(np.float32), "camera", Time(sec=1)))
    assert len(frame.points) == 500 and np.linalg.norm(frame.points, axis=1).max() <= 5.0
    assert intake.counts["points_out_of_range"] == 100 and intake.counts["clouds_thinned"] == 1
    with pytest.raises(CloudDropped, match="within max_range 5 m"):
        intake.cloud(create_cloud(far.astype(np.float32), "camera", Time(sec=1)))
    with pytest.raises(CloudDropped, match="nanosec 4000000000 is not below one second"):
        intake.cloud(create_cloud(near.astype(np.float32), "camera", Time(sec=1, nanosec=4_000_000_000)))
    state.header.stamp = Time(sec=2, nanosec=4_000_000_000)
    with pytest.raises(ValueError, match="nanosec"):
        intake.joint_state(state)
