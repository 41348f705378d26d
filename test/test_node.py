"""The partmotion node over real DDS: pairing, encoding, ~/predict, ~/articulation, errors,
concurrency, parameters."""

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from partmotion.srv import GetArticulation, PredictCloud
from partmotion_core.data.observe import ObservationConfig, moved_positions, observe, random_placement
from partmotion_core.data.procedural import make_object
from partmotion_core.metrics import axis_error_deg, emd, line_distance, part_iou
from partmotion_ros.node import PartMotionNode, StartupError
from partmotion_ros.pointcloud2 import create_cloud, read_field, read_xyz
from partmotion_ros.tools.harness import INSTALLED_NODE, wait_for

POSES = (0.3, 1.1)
QUERIES = [0.1, 0.7, 1.3]


@pytest.fixture(scope="module")
def scene():
    """A laptop seen twice in a sensor frame, and where the first frame's points go at each query."""
    obj = make_object("laptop", 12)
    rng = np.random.default_rng(3)
    placement = random_placement(rng)
    cfg = ObservationConfig(points=2048)
    o1 = observe(obj, [POSES[0]], placement, cfg, rng)
    o2 = observe(obj, [POSES[1]], placement, cfg, rng)
    truth = [moved_positions(obj, o1, [POSES[0]], [q], placement) for q in QUERIES]
    samples = [observe(obj, [q], placement, cfg, rng).points for q in QUERIES]
    moving = obj.link_mover[o1.draw.link] >= 0
    return {
        "clouds": (o1.points, o2.points),
        "truth": truth,
        "samples": samples,
        "moving": moving,
        "scale": float(np.ptp(np.concatenate([o1.points, o2.points]), axis=0).max()),
    }


class Rig:
    """The node and a client node, both under a namespace of their own (the `namespace` fixture)."""

    def __init__(self, ros, namespace, **params):
        context, self.executor = ros
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.node = PartMotionNode(context=context, namespace=namespace, parameter_overrides=overrides)
        self.client_node = Node("partmotion_test_client", context=context, namespace=namespace)
        self.cloud_pub = self.client_node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        self.joint_pub = self.client_node.create_publisher(JointState, "joint_states", 50)
        deep = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.predict = self.client_node.create_client(
            PredictCloud, "partmotion_node/predict", qos_profile=deep
        )
        self.reset = self.client_node.create_client(Trigger, "partmotion_node/reset")
        self.articulation = self.client_node.create_client(GetArticulation, "partmotion_node/articulation")
        self.status: list[DiagnosticArray] = []
        self.client_node.create_subscription(
            DiagnosticArray, "partmotion_node/status", self.status.append, 10
        )
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.markers: list[MarkerArray] = []
        self.segmentation: list[PointCloud2] = []
        self.client_node.create_subscription(
            MarkerArray, "partmotion_node/articulation_markers", self.markers.append, latched
        )
        self.client_node.create_subscription(
            PointCloud2, "partmotion_node/segmentation", self.segmentation.append, latched
        )
        self.executor.add_node(self.node)
        self.executor.add_node(self.client_node)
        assert self.predict.wait_for_service(timeout_sec=20), f"{namespace}/partmotion_node/predict is not up"
        assert wait_for(
            lambda: (
                self.cloud_pub.get_subscription_count() > 0 and self.joint_pub.get_subscription_count() > 0
            )
        )
        self.t = 1_000

    def send(self, points, pose, names=("lid_hinge",), frame="camera", cloud=None):
        self.t += 1
        stamp = self.client_node.get_clock().now().to_msg()
        stamp.sec, stamp.nanosec = self.t, 0
        js = JointState(name=list(names), position=[float(p) for p in np.atleast_1d(pose)])
        js.header.stamp = stamp
        self.joint_pub.publish(js)
        time.sleep(0.05)
        msg = cloud if cloud is not None else create_cloud(np.asarray(points, np.float32), frame, stamp)
        msg.header.stamp = stamp
        self.cloud_pub.publish(msg)

    def call(self, client, request, timeout=60):
        future = client.call_async(request)
        assert wait_for(future.done, timeout)
        return future.result()

    def ready(self):
        return any(
            s.status
            and s.status[0].values
            and dict((v.key, v.value) for v in s.status[0].values)["pair ready"] == "True"
            for s in list(self.status)
        )

    def send_until(self, predicate, *args, tries=5, **kwargs):
        """Clouds go best effort (sensor QoS): send again until the node has taken it."""
        for _ in range(tries):
            self.send(*args, **kwargs)
            if wait_for(predicate, 10):
                return True
        return False

    def send_pair(self, scene):
        self.status.clear()
        for _ in range(5):
            for points, pose in zip(scene["clouds"], POSES):
                self.send(points, pose)
            if wait_for(self.ready, 15):
                return
        raise AssertionError("the pair never became ready")


# (method, refine steps, moving-part EPE floor as a multiple of the identity's); the screw fit
# shares the hybrid's path through the node, and its search takes seconds: `make eval`
FULL_FLOW = [
    ("hybrid", 0, 0.1),
    pytest.param("screw-fit", 0, 0.1, marks=pytest.mark.eval),
    ("model", 0, 0.3),
    ("model", 30, 0.3),
]  # measured 0.055, 0.055, 0.15, 0.17


@pytest.mark.parametrize("method,refine_steps,floor", FULL_FLOW)
def test_full_flow_predicts_the_laptop(ros, namespace, scene, method, refine_steps, floor):
    rig = Rig(ros, namespace, method=method, refine_steps=refine_steps)
    rig.send_pair(scene)
    r = rig.call(rig.predict, PredictCloud.Request(joint_names=["lid_hinge"], positions=QUERIES))
    assert r.success, r.message
    assert len(r.clouds) == 3 and list(r.joint_names) == ["lid_hinge"]
    assert list(r.first_positions) == [POSES[0]] and list(r.second_positions) == [POSES[1]]
    assert list(r.extrapolated) == [True, False, True] and "extrapolated" in r.message
    moving = scene["moving"]
    for cloud, truth, sample, q in zip(r.clouds, scene["truth"], scene["samples"], QUERIES):
        assert cloud.header.frame_id == "camera" and cloud.width == 2048
        pred = read_xyz(cloud).points.astype(np.float64)
        epe = np.linalg.norm(pred - truth, axis=1)[moving].mean()
        identity = np.linalg.norm(scene["clouds"][0] - truth, axis=1)[moving].mean()
        assert epe < floor * identity, f"query {q}: moving-part EPE {epe:.3f} m vs identity {identity:.3f} m"
        sub = slice(0, 2048, 4)  # EMD on 512 points beside its sampling floor, reported in the log
        print(
            f"φ3={q}: EPE moving {epe / scene['scale'] * 100:.2f} (identity "
            f"{identity / scene['scale'] * 100:.2f}), "
            f"EMD {emd(pred[sub], sample[sub]) / scene['scale'] * 100:.2f}, floor "
            f"{emd(truth[sub], sample[sub]) / scene['scale'] * 100:.2f}"
        )

    # the fits say how they went, per joint, in the status
    values = dict((v.key, v.value) for v in rig.status[-1].status[0].values)
    if method != "model":
        assert (
            values["fit lid_hinge"].startswith("revolute, residual ")
            and "FELL BACK" not in values["fit lid_hinge"]
        )
    # reset clears the buffer: no pair any more
    assert rig.call(rig.reset, Trigger.Request()).success
    r = rig.call(rig.predict, PredictCloud.Request(positions=[0.5]))
    assert not r.success and "no frame pair" in r.message


def send_observed_pair(rig, pair):
    """Send the pair until the node has published its joints, and keep the messages that are
    the node's (a latched one of an earlier test's node can still arrive; colours go as float32,
    so markers are matched by their points)."""

    def points(markers):
        return [m.points for m in markers.markers]

    def mine():
        pair = rig.node.pair
        if pair is None:
            return [], []
        return (
            [m for m in rig.segmentation if m == pair.segmentation],
            [m for m in rig.markers if points(m) == points(pair.markers)],
        )

    for _ in range(5):
        for cloud, pose in zip(pair.clouds, (pair.q1, pair.q2)):
            rig.send(cloud, pose, names=pair.names)
        if wait_for(lambda: all(mine()), 20):
            rig.segmentation[:], rig.markers[:] = mine()
            return
    raise AssertionError("no joints were published for the pair")


def test_articulation_service_and_topics_give_the_door_hinge(ros, namespace, observed_pair):
    rig = Rig(ros, namespace)  # the default method
    r = rig.call(rig.articulation, GetArticulation.Request())
    assert not r.success and "no frame pair" in r.message and not r.joints
    # doors 0-7 opened 0.2 -> 1.1 rad: the default's axis median 0.97° off, max 2.5° (doors 1 and
    # 3 above the 2° asked for); door 0 is a typical one
    door = observed_pair("door", 0, [0.2], [1.1])
    send_observed_pair(rig, door)
    r = rig.call(rig.articulation, GetArticulation.Request())
    assert r.success, r.message
    (joint,) = r.joints
    assert joint.name == "door_hinge" and joint.type == "revolute" and not joint.fallback
    axis = np.array([joint.axis.x, joint.axis.y, joint.axis.z])
    pivot = np.array([joint.pivot.x, joint.pivot.y, joint.pivot.z])
    assert axis_error_deg(axis, door.axes[0]) <= 2.0  # measured 1.06°
    assert line_distance(pivot, door.points[0], door.axes[0]) <= 0.02 * door.extent
    assert abs(joint.rate - 1.0) < 0.05 and joint.residual >= 0 and joint.part_extent > 0
    assert list(r.joint_names) == ["door_hinge"] and list(r.first_positions) == [0.2]
    # the labelled first cloud: a uint32 label per point, 1 on the leaf
    for cloud in (r.segmentation, rig.segmentation[-1]):
        labels = read_field(cloud, "label")
        assert cloud.header.frame_id == "camera" and labels.dtype == np.uint32 and len(labels) == 2048
        assert set(np.unique(labels)) <= {0, 1} and joint.part_points == int((labels == 1).sum())
        assert part_iou(labels == 1, door.labels == 0) >= 0.9  # measured 0.96
    # the markers: the previous pair's cleared, an arrow along the hinge, its sweep, its name
    markers = rig.markers[-1].markers
    assert markers[0].action == Marker.DELETEALL
    markers = markers[1:]
    (arrow,) = [m for m in markers if m.type == Marker.ARROW]
    (sweep,) = [m for m in markers if m.type == Marker.LINE_STRIP]
    (text,) = [m for m in markers if m.type == Marker.TEXT_VIEW_FACING]
    assert all(m.header.frame_id == "camera" for m in markers)
    ends = np.array([[q.x, q.y, q.z] for q in arrow.points])
    assert axis_error_deg(ends[1] - ends[0], door.axes[0]) <= 2.0
    assert line_distance(ends.mean(0), door.points[0], door.axes[0]) <= 0.02 * door.extent
    # the far corner swings on a circle about the true hinge, over 2.7 rad (the observed 0.9 rad
    # and as much again either side): its radius stays within 5% of the extent (measured 3.3%:
    # the axis is 1° off)
    swept = np.array([[q.x, q.y, q.z] for q in sweep.points])
    radii = [line_distance(x, door.points[0], door.axes[0]) for x in swept]
    assert len(swept) > 10 and np.ptp(radii) <= 0.05 * door.extent and min(radii) > 0.3 * door.extent
    assert "door_hinge" in text.text and "revolute" in text.text
    # after a reset no joints are given
    assert rig.call(rig.reset, Trigger.Request()).success
    assert not rig.call(rig.articulation, GetArticulation.Request()).success


def test_two_moving_joints_are_both_answered(ros, namespace, observed_pair):
    rig = Rig(ros, namespace)
    fridge = observed_pair("refrigerator", 4, [0.1, 0.2], [0.9, 1.2])
    send_observed_pair(rig, fridge)
    r = rig.call(rig.articulation, GetArticulation.Request())
    assert r.success and [j.name for j in r.joints] == fridge.names, r.message
    labels = read_field(r.segmentation, "label")
    assert {1, 2} <= set(np.unique(labels))
    # two doors that open together (docs/several_joints.md): measured through the API 5.1° and
    # 0.9° off, IoU 0.74 and 0.80
    for k, joint in enumerate(r.joints):
        axis = np.array([joint.axis.x, joint.axis.y, joint.axis.z])
        assert (
            axis_error_deg(axis, fridge.axes[k]) <= 8.0
            and part_iou(labels == k + 1, fridge.labels == k) >= 0.6
        )
    assert len([m for m in rig.markers[-1].markers[1:] if m.type == Marker.ARROW]) == 2


def test_a_pair_with_more_moving_joints_than_max_joints_is_refused_in_our_words(
    ros, namespace, observed_pair
):
    """Two doors moved and the node takes at most one: no pair is made, the error names the bound
    (status and log), and the node keeps serving."""
    rig = Rig(ros, namespace, method="screw-fit", max_joints=1)
    fridge = observed_pair("refrigerator", 4, [0.1, 0.2], [0.9, 1.2])
    for _ in range(3):
        for cloud, pose in zip(fridge.clouds, (fridge.q1, fridge.q2)):
            rig.send(cloud, pose, names=fridge.names)
        if wait_for(lambda: rig.node.counts["encode_errors"] > 0, 10):
            break
    assert rig.node.last_error == "encoding failed: the fit takes at most 1 joints moving at once, got 2"
    r = rig.call(rig.articulation, GetArticulation.Request())
    assert not r.success and rig.node.pair is None


def test_a_joint_that_held_still_is_held(ros, namespace, scene):
    """A JointState with a second joint that does not move (a cabinet's other doors): the pair is
    encoded on the lid alone, and queries must keep the other joint where it was."""
    rig = Rig(ros, namespace, method="model")
    names = ("lid_hinge", "drawer_slide")
    rig.status.clear()
    for _ in range(5):
        for points, pose in zip(scene["clouds"], POSES):
            rig.send(points, [pose, 0.25], names=names)
        if wait_for(rig.ready, 15):
            break
    r = rig.call(
        rig.predict, PredictCloud.Request(joint_names=["drawer_slide", "lid_hinge"], positions=[0.25, 0.7])
    )
    assert r.success, r.message
    assert list(r.joint_names) == list(names) and list(r.extrapolated) == [False]
    pred = read_xyz(r.clouds[0]).points.astype(np.float64)
    moving, truth = scene["moving"], scene["truth"][1]
    identity = np.linalg.norm(scene["clouds"][0] - truth, axis=1)[moving].mean()
    assert np.linalg.norm(pred - truth, axis=1)[moving].mean() < 0.6 * identity
    r = rig.call(rig.predict, PredictCloud.Request(joint_names=list(names), positions=[0.7, 0.6]))
    assert not r.success and "drawer_slide did not move" in r.message and "0.25" in r.message
    # the pair was split with min_pose_delta 0.05; a larger value set later does not loosen that
    assert rig.node.set_parameters([Parameter("min_pose_delta", value=0.5)])[0].successful
    r = rig.call(rig.predict, PredictCloud.Request(joint_names=list(names), positions=[0.7, 0.4]))
    assert not r.success and "drawer_slide did not move" in r.message


def test_bad_inputs_are_refused_and_the_node_keeps_serving(ros, namespace, scene):
    rig = Rig(ros, namespace, max_extrapolation=0.5)
    c1, _ = scene["clouds"]
    # φ1 == φ2: no pair forms
    rig.send(c1, POSES[0])
    rig.send(c1 + 0.001, POSES[0])
    time.sleep(0.5)
    r = rig.call(rig.predict, PredictCloud.Request(positions=[0.5]))
    assert not r.success and "no frame pair" in r.message
    # NaN-only, empty and xyz-less clouds are dropped and counted, not fatal
    no_z = create_cloud(c1.astype(np.float32), "camera")
    no_z.fields = [f for f in no_z.fields if f.name != "z"]
    for points, cloud in ((np.full((500, 3), np.nan), None), (np.zeros((0, 3)), None), (None, no_z)):
        before = rig.node.counts["dropped_bad"]
        assert rig.send_until(lambda: rig.node.counts["dropped_bad"] > before, points, 0.9, cloud=cloud)
    # a cloud whose joint state names other joints is not paired
    rig.send(c1, 0.9, names=("other_joint",))
    rig.send_pair(scene)
    bad_requests = [
        (PredictCloud.Request(joint_names=["wrong"], positions=[0.5]), "do not match"),
        (PredictCloud.Request(positions=[float("nan")]), "NaN"),
        (PredictCloud.Request(positions=[]), "n_queries"),
        (PredictCloud.Request(positions=[5.0]), "refused"),
    ]
    for request, text in bad_requests:
        r = rig.call(rig.predict, request)
        assert not r.success and text in r.message, r.message
    assert rig.call(rig.predict, PredictCloud.Request(positions=[0.6])).success  # still serving


def test_concurrent_calls_are_all_answered(ros, namespace, scene):
    rig = Rig(ros, namespace)
    rig.send_pair(scene)
    with ThreadPoolExecutor(20) as pool:
        results = list(
            pool.map(
                lambda q: rig.call(rig.predict, PredictCloud.Request(positions=[q]), timeout=120),
                np.linspace(0.3, 1.1, 20),
            )
        )
    assert all(r.success for r in results) and len(results) == 20


def test_a_request_past_max_queries_is_refused_naming_the_bound(ros, namespace, scene):
    rig = Rig(ros, namespace, max_queries=8, max_response_points=10_000)
    rig.send_pair(scene)
    r = rig.call(rig.predict, PredictCloud.Request(positions=list(np.linspace(0.3, 1.1, 9))))
    assert not r.success and "9 query poses exceed max_queries (8)" in r.message and not r.clouds
    # 8 x 2048 points
    r = rig.call(rig.predict, PredictCloud.Request(positions=list(np.linspace(0.3, 1.1, 8))))
    assert not r.success and r.message.startswith(
        "8 queries x 2048 points exceed max_response_points (10000)"
    )
    r = rig.call(rig.predict, PredictCloud.Request(positions=list(np.linspace(0.3, 1.1, 4))))
    assert r.success and len(r.clouds) == 4


@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"crop_min": [0.0, 0.0, 0.0], "crop_max": [1.0, -1.0, 1.0]}, "must lie below crop_max"),
        ({"crop_min": [float("nan")] * 3, "crop_max": [1.0] * 3}, "must be finite"),
    ],
)
def test_a_crop_box_that_cannot_work_is_refused_at_start(ros, overrides, message):
    context, _ = ros
    with pytest.raises(StartupError, match=message):
        PartMotionNode(
            context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]
        )


def test_reset_discards_an_encode_in_flight(ros, namespace, scene):
    """~/reset while a pair encodes (the screw fit takes seconds): the finished encode is thrown
    away, so no pair is ready afterwards and predict refuses."""
    rig = Rig(ros, namespace, method="screw-fit")
    node = rig.node
    for _ in range(5):
        for points, pose in zip(scene["clouds"], POSES):
            rig.send(points, pose)
        if wait_for(lambda: node.intake.pair is not None, 10):
            break
    assert node.intake.pair is not None and node.pair is None  # queued or encoding, not done
    assert rig.call(rig.reset, Trigger.Request()).success
    assert wait_for(lambda: node.counts["encodes_discarded"] == 1, 60)
    assert node.pair is None and node.counts["encodes"] == 0
    r = rig.call(rig.predict, PredictCloud.Request(positions=[0.5]))
    assert not r.success and "no frame pair" in r.message


def test_parameter_validation(ros, namespace):
    rig = Rig(ros, namespace)
    node = rig.node
    assert not node.set_parameters([Parameter("min_pose_delta", value=-1.0)])[0].successful
    assert not node.set_parameters([Parameter("device", value="gpu")])[0].successful
    result = node.set_parameters([Parameter("cloud_topic", value="elsewhere")])[0]
    assert not result.successful and "read-only" in result.reason  # read at start-up
    assert not node.set_parameters([Parameter("refine_steps", value=5)])[0].successful
    assert not node.set_parameters([Parameter("crop_min", value=[0.0, 1.0])])[0].successful
    # a crop box that is not finite, or inverted, would switch the crop off or drop every cloud
    result = node.set_parameters_atomically(
        [Parameter("crop_min", value=[float("nan")] * 3), Parameter("crop_max", value=[1.0] * 3)]
    )
    assert not result.successful and result.reason == "crop_min and crop_max must be finite"
    result = node.set_parameters_atomically(
        [Parameter("crop_min", value=[0.0, 2.0, 0.0]), Parameter("crop_max", value=[1.0] * 3)]
    )
    assert not result.successful and "must lie below crop_max" in result.reason
    assert node.intake.crop is None
    assert not node.set_parameters([Parameter("max_joint_position", value=1e6)])[
        0
    ].successful  # beyond the Predictor's bound
    assert (
        node.set_parameters([Parameter("max_range", value=3.0)])[0].successful
        and node.intake.max_range == 3.0
    )
    assert node.set_parameters([Parameter("min_pose_delta", value=0.2)])[0].successful
    assert node.intake.buffer.min_pose_delta == 0.2


def test_target_frame_and_crop_box(ros, namespace, scene):
    c1, c2 = scene["clouds"]
    lo, hi = np.minimum(c1.min(0), c2.min(0)) - 0.05, np.maximum(c1.max(0), c2.max(0)) + 0.05
    rig = Rig(ros, namespace, target_frame="camera", crop_min=lo.tolist(), crop_max=hi.tolist())
    before = rig.node.counts["dropped_bad"]
    assert rig.send_until(lambda: rig.node.counts["dropped_bad"] > before, c1, POSES[0], frame="elsewhere")
    far = np.concatenate([c1, c1 + 50.0])  # the copy far away lies outside the crop box
    assert rig.send_until(lambda: rig.node.intake.buffer.reference is not None, far, POSES[0])
    assert rig.send_until(rig.ready, c2, POSES[1])
    assert len(rig.node.pair.first.points) == len(c1)


def _stops_cleanly(proc, sig: str) -> None:
    """Send `sig`: the process exits 0 within 30 s, without a traceback (its output if not)."""
    import signal
    import subprocess

    proc.send_signal(getattr(signal, sig))
    try:
        out, _ = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f"still running 30 s after {sig}:\n{proc.communicate()[0][-3000:]}")
    assert proc.returncode == 0, out[-2000:]
    assert "Traceback" not in out


def _node_process(name: str):
    import os
    import subprocess

    return subprocess.Popen(
        [str(INSTALLED_NODE), "--ros-args", "-r", f"__node:={name}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_installed_executable_shuts_down_cleanly(ros, sig):
    """The executable `ros2 run partmotion partmotion_node` starts comes up and exits 0 on a signal."""
    import os

    name = f"partmotion_shutdown_{sig.lower()}_{os.getpid()}"  # not a name earlier tests' nodes used
    proc = _node_process(name)
    try:
        context, executor = ros
        client_node = Node("shutdown_probe", context=context)
        executor.add_node(client_node)
        client = client_node.create_client(Trigger, f"/{name}/reset")
        assert client.wait_for_service(timeout_sec=60), "the node did not come up"
        _stops_cleanly(proc, sig)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_signal_while_the_node_is_built_stops_it_once_built():
    """SIGTERM sent as soon as the executable catches it (before torch is imported): the node is
    built, and it exits 0."""
    import os
    import time

    proc = _node_process(f"partmotion_early_stop_{os.getpid()}")
    try:
        status = f"/proc/{proc.pid}/status"
        deadline = time.monotonic() + 30
        caught = 0
        while not caught >> 14 & 1 and proc.poll() is None and time.monotonic() < deadline:
            with open(status) as f:  # SigCgt: the signals the process has handlers for, bit n-1 for n
                caught = int(next(line for line in f if line.startswith("SigCgt:")).split()[1], 16)
            time.sleep(0.005)
        assert caught >> 14 & 1, "the executable never caught SIGTERM"
        _stops_cleanly(proc, "SIGTERM")
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize(
    "method,refine_steps,message",
    [
        ("magic", 0, "method must be one of hybrid, screw-fit, model"),
        ("hybrid", 30, "refine_steps is for method 'model' only"),
    ],
)
def test_a_method_that_cannot_work_is_refused_at_start(ros, method, refine_steps, message):
    context, _ = ros
    with pytest.raises(StartupError, match=message):
        PartMotionNode(
            context=context,
            parameter_overrides=[
                Parameter("method", value=method),
                Parameter("refine_steps", value=refine_steps),
            ],
        )


@pytest.mark.parametrize(
    "param,value,message",
    [
        ("method", "magic", "method must be one of hybrid, screw-fit, model, got 'magic'"),
        ("model_path", "/nonexistent/model.pt", "checkpoint /nonexistent/model.pt does not exist"),
    ],
)
def test_installed_executable_fails_fast_on_a_setting_that_cannot_work(param, value, message):
    """A launch system or supervisor sees the failure: exit status 1 and one sentence, no traceback."""
    import os
    import subprocess

    exe = INSTALLED_NODE
    proc = subprocess.run(
        [str(exe), "--ros-args", "-p", f"{param}:={value}"],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=120,
    )
    assert proc.returncode == 1
    err = proc.stderr.strip().splitlines()
    assert err[-1] == f"partmotion_node: error: cannot start: {message}" and "Traceback" not in proc.stderr
