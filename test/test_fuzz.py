"""Fuzzing the installed node over DDS: hypothesis-made PointCloud2, JointState and PredictCloud
requests (malformed layouts, garbage values, implausible poses, bad stamps, huge requests). The node
must stay up, never answer `success: true` with a point that is not finite or out of reach, keep
its memory bounded, log no traceback, and still serve a valid pair afterwards."""

import os
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_srvs.srv import Trigger

from partmotion.srv import GetArticulation, PredictCloud
from partmotion_core.data.observe import ObservationConfig, observe, random_placement
from partmotion_core.data.procedural import make_object
from partmotion_ros.intake import MAX_RANGE
from partmotion_ros.pointcloud2 import create_cloud, read_xyz
from partmotion_ros.tools.harness import (
    INSTALLED_LIFECYCLE_NODE,
    INSTALLED_NODE,
    LifecycleClient,
    installed_node,
    memory_mb,
    wait_for,
)

JOINT = "door_hinge"
# inputs of all kinds (clouds, joint states, requests, resets, pairs) per executable: `make test`
# sends 150 to the plain node and 50 to the managed one, whose callbacks are the same behind its
# transitions; `make eval` 600 to each
RUNS = [
    (INSTALLED_NODE, 150),
    (INSTALLED_LIFECYCLE_NODE, 50),
    *(pytest.param(e, 600, marks=pytest.mark.eval) for e in (INSTALLED_NODE, INSTALLED_LIFECYCLE_NODE)),
]
MAX_RSS_MB = 1.5 * 1024
# An answer within reach: the inputs lie within max_range of the sensor and the node refuses
# predictions farther than twice the object's size from it.
REACH = 5 * MAX_RANGE

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1e300, -1e30, 0.3, 1.1])
)
stamps = st.builds(
    Time, sec=st.integers(1000, 1003), nanosec=st.sampled_from([0, 1, 4_000_000_000, 999_999_999])
)


def garbage_layout(fields, point_step, width, height, row_step, bigendian, data, stamp):
    msg = PointCloud2(
        height=height, width=width, point_step=point_step, row_step=row_step, is_bigendian=bigendian
    )
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=c) for n, o, d, c in fields]
    msg.data = data
    msg.header.frame_id, msg.header.stamp = "camera", stamp
    return msg


def garbage_values(seed, n, scale, nan_rate, stamp):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)) * scale
    points[rng.random(n) < nan_rate] = np.nan
    return create_cloud(points.astype(np.float64 if scale > 1e30 else np.float32), "camera", stamp)


clouds = st.one_of(
    st.builds(
        garbage_layout,
        st.lists(
            st.tuples(
                st.sampled_from(["x", "y", "z", "intensity", ""]),
                st.integers(0, 40),
                st.integers(0, 9),
                st.integers(0, 3),
            ),
            max_size=5,
        ),
        st.integers(0, 48),
        st.integers(0, 400),
        st.integers(0, 3),
        st.integers(0, 20_000),
        st.booleans(),
        st.binary(max_size=20_000),
        stamps,
    ),
    st.builds(
        garbage_values,
        st.integers(0, 2**32 - 1),
        st.integers(0, 5000),
        st.sampled_from([1e-9, 0.5, 1.0, 1e3, 1e6, 1e30, 1e300]),
        st.sampled_from([0.0, 0.5, 1.0]),
        stamps,
    ),
)
joint_states = st.builds(
    lambda names, positions, stamp: _joint_state(names, positions, stamp),
    st.lists(st.sampled_from([JOINT, "other", ""]), max_size=3),
    st.lists(floats, max_size=4),
    stamps,
)
# requests: plausible ones (they must pass or fail cleanly on whatever pair the fuzzing left) and garbage
requests = st.builds(
    lambda names, positions: PredictCloud.Request(joint_names=names, positions=positions),
    st.one_of(st.just([]), st.just([JOINT]), st.lists(st.sampled_from([JOINT, "other", ""]), max_size=3)),
    st.one_of(
        st.lists(st.floats(-0.5, 2.0), min_size=1, max_size=70),
        st.lists(floats, max_size=80),
        st.just([0.5] * 100_000),
    ),
)


def door_variant(points, offset, scale, flip):
    """The valid door cloud moved away, scaled, or with its byte order flag flipped (the data stays
    little-endian: every value is read as garbage)."""
    msg = create_cloud(((points + offset) * scale).astype(np.float32), "camera")
    msg.is_bigendian = flip
    return msg


# a pair of frames, each cloud the valid door or a variant (offset m, scale, byte-order flag flipped),
# each at a position (some implausible); drawn by the test's own generator, so that every combination
# comes up (hypothesis favours the first of a list)
VARIANTS = [
    (0.0, 1.0, False),
    (50.0, 1.0, False),
    (5e3, 1.0, False),
    (1e6, 1.0, False),
    (0.0, 1e3, False),
    (0.0, 1e30, False),
    (0.0, 1.0, True),
]
POSES = [(0.2, 1.1), (0.9, 0.25), (1e300, 1.1), (-50.0, 0.3), (0.2, 1e300)]


def _joint_state(names, positions, stamp):
    msg = JointState(name=names, position=positions)
    msg.header.stamp = stamp
    return msg


def door_pair():
    obj = make_object("door", 0)
    rng = np.random.default_rng(0)
    placement = random_placement(rng)
    cfg = ObservationConfig(points=2048)
    return [observe(obj, [q], placement, cfg, rng).points for q in (0.2, 1.1)], (0.2, 1.1)


@pytest.mark.parametrize("executable,examples", RUNS, ids=lambda v: getattr(v, "name", str(v)))
def test_fuzzed_inputs_never_take_the_node_down_or_pass_as_success(ros, tmp_path, executable, examples):
    name = f"partmotion_fuzz_{os.getpid()}"
    with (
        open(tmp_path / "node.log", "w") as log,
        installed_node(name, log=log, executable=executable) as proc,
    ):
        fuzz_node(ros, name, proc, examples, managed=executable == INSTALLED_LIFECYCLE_NODE)
    text = (tmp_path / "node.log").read_text()
    assert "Traceback" not in text, text[-3000:]
    assert proc.returncode == 0, text[-3000:]


def fuzz_node(ros, name, proc, examples: int, managed: bool):
    context, executor = ros
    client = Node("partmotion_fuzzer", context=context)
    executor.add_node(client)
    if managed:  # brought up as a lifecycle manager would
        lifecycle = LifecycleClient(client, f"/{name}")
        assert lifecycle.wait() and lifecycle.bring_up(), "the managed node did not come up"
    cloud_pub = client.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
    joint_pub = client.create_publisher(JointState, "joint_states", 50)
    predict = client.create_client(PredictCloud, f"/{name}/predict")
    articulation = client.create_client(GetArticulation, f"/{name}/articulation")
    reset = client.create_client(Trigger, f"/{name}/reset")
    successes = []

    def call(cli, request):
        future = cli.call_async(request)
        assert wait_for(future.done, 10), "the node did not answer within 10 s"
        return future.result()

    def check(response) -> bool:
        assert proc.poll() is None, "the node died"
        if response.success:
            for cloud in response.clouds:
                points = read_xyz(cloud, skip_nans=False).points
                assert np.isfinite(points).all() and np.linalg.norm(points, axis=1).max() <= REACH, (
                    response.message
                )
            successes.append(response)
        else:
            assert response.message and "Traceback" not in response.message
        return response.success

    def send_valid_pair(sec):
        points, poses = door_pair()
        for k, (cloud, pose) in enumerate(zip(points, poses)):
            stamp = Time(sec=sec + k)
            js = JointState(name=[JOINT], position=[pose])
            js.header.stamp = stamp
            joint_pub.publish(js)
            time.sleep(0.05)
            cloud_pub.publish(create_cloud(cloud.astype(np.float32), "camera", stamp))
            time.sleep(0.05)

    assert predict.wait_for_service(timeout_sec=60), "the node did not come up"
    assert wait_for(lambda: cloud_pub.get_subscription_count() > 0 and joint_pub.get_subscription_count() > 0)
    for attempt in range(5):  # a valid pair first, so the requests meet a ready node
        send_valid_pair(100 + 10 * attempt)
        if wait_for(lambda: call(predict, PredictCloud.Request(positions=[0.5])).success, 10):
            break

    sent = dict.fromkeys(["cloud", "joint state", "predict", "pair", "articulation", "reset"], 0)
    door, _ = door_pair()
    clock = [10_000]
    rng = np.random.default_rng(0)

    def variant_pair(_):  # a third of them the valid pair, so that requests meet a ready node
        if rng.random() < 1 / 3:
            return VARIANTS[0], VARIANTS[0], POSES[0]
        return (
            VARIANTS[rng.integers(len(VARIANTS))],
            VARIANTS[rng.integers(len(VARIANTS))],
            POSES[rng.integers(len(POSES))],
        )

    every_pair = st.integers().map(variant_pair)
    made = {
        "cloud": clouds,
        "joint state": joint_states,
        "predict": requests,
        "pair": every_pair,
        "articulation": st.just(GetArticulation.Request()),
        "reset": st.just(Trigger.Request()),
    }
    # interleaved in a fixed order, so garbage frames pair with valid ones and the requests meet those
    # pairs; every kind in its share however few the examples
    share = ["cloud"] * 4 + ["joint state"] * 3 + ["predict"] * 4 + ["pair", "articulation", "reset"]
    kinds = rng.permutation(np.resize(share, examples))

    @settings(
        max_examples=1,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
    )
    @given(st.data())
    def fuzz(data):
        for kind in kinds:
            msg = data.draw(made[kind])
            sent[kind] += 1
            if kind == "cloud":
                cloud_pub.publish(msg)
            elif kind == "joint state":
                joint_pub.publish(msg)
            elif kind == "predict":
                check(call(predict, msg))
            elif kind == "pair":
                # after a reset, so the pair is this one (it must not be answered as success)
                assert call(reset, Trigger.Request()).success
                for cloud, (offset, scale, flip), q in (
                    (door[0], msg[0], msg[2][0]),
                    (door[1], msg[1], msg[2][1]),
                ):
                    clock[0] += 1
                    js = JointState(name=[JOINT], position=[q])
                    js.header.stamp = Time(sec=clock[0])
                    joint_pub.publish(js)
                    time.sleep(0.02)
                    frame = door_variant(cloud, offset, scale, flip)
                    frame.header.stamp = Time(sec=clock[0])
                    cloud_pub.publish(frame)
                # until the encode lands (1-3 s here), or, for a pair that must be refused, a while
                valid = msg[0] == msg[1] == VARIANTS[0] and max(map(abs, msg[2])) < 100
                wait_for(
                    lambda: check(call(predict, PredictCloud.Request(positions=[0.6]))), 8 if valid else 1.5
                )
            elif kind == "articulation":
                r = call(articulation, msg)
                assert r.success or r.message
            else:
                assert call(reset, msg).success
            assert proc.poll() is None, f"the node died after a {kind}"

    fuzz()
    time.sleep(2)  # what the worker was encoding lands
    check(call(predict, PredictCloud.Request(positions=[0.5])))
    print(f"sent {sent}; {len(successes)} predict answers succeeded")
    assert successes, "no request ever succeeded: the fuzzing never reached the answer checks"

    # after all of it, a valid pair is still served
    assert call(reset, Trigger.Request()).success
    for attempt in range(5):
        send_valid_pair(5000 + 10 * attempt)
        if wait_for(
            lambda: call(predict, PredictCloud.Request(joint_names=[JOINT], positions=[0.6])).success, 20
        ):
            break
    r = call(predict, PredictCloud.Request(joint_names=[JOINT], positions=[0.6]))
    assert r.success, r.message
    check(r)
    assert memory_mb(proc.pid, "VmHWM") < MAX_RSS_MB, f"peak RSS {memory_mb(proc.pid, 'VmHWM'):.0f} MB"
