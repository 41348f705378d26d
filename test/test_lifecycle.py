"""The managed node (partmotion_lifecycle_node): every transition over DDS, what it does while
inactive, a bad checkpoint at configure, memory over configure cycles, and the same answers as
the plain node."""

import time

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2

from partmotion.srv import PredictCloud
from partmotion_ros.lifecycle_node import ManagedPartMotionNode
from partmotion_ros.node import PartMotionNode
from partmotion_ros.pointcloud2 import create_cloud, read_xyz
from partmotion_ros.tools.harness import (
    INSTALLED_LIFECYCLE_NODE,
    LifecycleClient,
    installed_node,
    memory_mb,
    wait_for,
)

Q1, Q2 = 0.2, 1.1


class Client:
    """Publishers into a node's namespace and its services, from a node of the test's own."""

    def __init__(self, ros, namespace: str, name: str = "partmotion_node"):
        context, executor = ros
        self.node = Node("lifecycle_test_client", context=context, namespace=namespace)
        executor.add_node(self.node)
        self.clouds = self.node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        self.joints = self.node.create_publisher(JointState, "joint_states", 50)
        self.predict = self.node.create_client(PredictCloud, f"{name}/predict")
        self.set_parameters = self.node.create_client(SetParameters, f"{name}/set_parameters")
        self.lifecycle = LifecycleClient(self.node, f"{namespace}/{name}")
        self.sec = 100

    def call(self, client, request, timeout: float = 60.0):
        assert client.wait_for_service(timeout_sec=20), f"{client.srv_name} is not up"
        future = client.call_async(request)
        assert wait_for(future.done, timeout)
        return future.result()

    def ask(self, q: float = 0.6) -> PredictCloud.Response:
        return self.call(self.predict, PredictCloud.Request(positions=[q]))

    def send(self, pair) -> None:
        """The pair's two frames, each with its joint state, at new stamps."""
        for cloud, q in zip(pair.clouds, (pair.q1, pair.q2)):
            self.sec += 1
            js = JointState(name=pair.names, position=[float(x) for x in q])
            js.header.stamp.sec = self.sec
            self.joints.publish(js)
            time.sleep(0.05)
            msg = create_cloud(cloud.astype(np.float32), "camera")
            msg.header.stamp.sec = self.sec
            self.clouds.publish(msg)
            time.sleep(0.05)

    def connected(self) -> bool:
        return self.clouds.get_subscription_count() > 0 and self.joints.get_subscription_count() > 0

    def serve(self, pair, tries: int = 5) -> PredictCloud.Response:
        """Send the pair until the node answers for it (clouds go best effort)."""
        assert wait_for(self.connected, 20), "the node's subscriptions did not come up"
        for _ in range(tries):
            self.send(pair)
            if wait_for(lambda: self.ask().success, 15):
                break
        return self.ask()

    def set_model_path(self, path: str):
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=path)
        request = SetParameters.Request(parameters=[ParameterMsg(name="model_path", value=value)])
        return self.call(self.set_parameters, request).results[0]


def test_every_transition_of_the_installed_managed_node(ros, namespace, observed_pair, tmp_path):
    door = observed_pair("door", 0, [Q1], [Q2])
    client = Client(ros, namespace)
    lc = client.lifecycle
    params = {"model_path": "/nonexistent/model.pt"}
    with (
        open(tmp_path / "node.log", "w") as log,
        installed_node("partmotion_node", params, log, INSTALLED_LIFECYCLE_NODE, namespace) as proc,
    ):
        assert lc.wait(), "the managed node did not come up"
        assert lc.state() == "unconfigured"
        assert not lc.change(Transition.TRANSITION_ACTIVATE)  # not a transition of this state: refused
        # a checkpoint that does not exist fails configure; the node stays unconfigured and alive
        assert not lc.change(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == "unconfigured" and proc.poll() is None
        assert client.set_model_path("").successful  # unconfigured: read-only parameters may change
        assert lc.change(Transition.TRANSITION_CONFIGURE) and lc.state() == "inactive"
        result = client.set_model_path("/elsewhere.pt")
        assert not result.successful and "clean the node up" in result.reason  # loaded: read-only
        # configured, not active: ~/predict does not exist yet; active, it serves a pair
        assert not client.predict.wait_for_service(timeout_sec=0.5)
        assert lc.change(Transition.TRANSITION_ACTIVATE) and lc.state() == "active"
        r = client.serve(door)
        assert r.success and len(r.clouds) == 1, r.message
        # inactive: refuses with a message that says so, and takes no frames
        assert lc.change(Transition.TRANSITION_DEACTIVATE) and lc.state() == "inactive"
        r = client.ask()
        assert not r.success and r.message.startswith("partmotion_node is inactive") and not r.clouds
        client.send(door)
        time.sleep(1.0)
        assert lc.change(Transition.TRANSITION_ACTIVATE) and lc.state() == "active"
        assert "no frame pair" in client.ask().message  # nothing was taken while inactive
        assert client.serve(door).success  # a new pair is served
        assert lc.change(Transition.TRANSITION_DEACTIVATE)
        assert lc.change(Transition.TRANSITION_CLEANUP) and lc.state() == "unconfigured"
        assert not client.predict.wait_for_service(timeout_sec=0.5)  # the services went with the method
        # shutdown from unconfigured ends the process, cleanly
        assert lc.change(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert proc.wait(timeout=20) == 0
    text = (tmp_path / "node.log").read_text()
    assert "cannot configure: checkpoint /nonexistent/model.pt does not exist" in text, text[-2000:]
    assert "Traceback" not in text, text[-3000:]


@pytest.mark.parametrize(
    "transitions",
    [
        [Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_INACTIVE_SHUTDOWN],
        [
            Transition.TRANSITION_CONFIGURE,
            Transition.TRANSITION_ACTIVATE,
            Transition.TRANSITION_ACTIVE_SHUTDOWN,
        ],
    ],
    ids=["inactive", "active"],
)
def test_shutdown_from_any_state_ends_the_process(ros, namespace, transitions, tmp_path):
    lc = Client(ros, namespace).lifecycle
    with (
        open(tmp_path / "node.log", "w") as log,
        installed_node("partmotion_node", {}, log, INSTALLED_LIFECYCLE_NODE, namespace) as proc,
    ):
        assert lc.wait()
        assert all(lc.change(t) for t in transitions)
        assert proc.wait(timeout=20) == 0
    assert "Traceback" not in (tmp_path / "node.log").read_text()


CYCLES = 8  # a thread's own arena showed by the sixth (docs/design.md)


def test_configure_cycles_keep_memory_flat(ros, namespace, observed_pair):
    """configure, activate, a pair served, deactivate, cleanup: CYCLES times, and the resident
    memory after the last cycle within 5 % of the first's."""
    door = observed_pair("door", 0, [Q1], [Q2])
    client = Client(ros, namespace)
    lc = client.lifecycle
    rss = []
    with installed_node("partmotion_node", {}, None, INSTALLED_LIFECYCLE_NODE, namespace) as proc:
        assert lc.wait()
        for _ in range(CYCLES):
            assert lc.bring_up()
            assert client.serve(door).success
            assert lc.change(Transition.TRANSITION_DEACTIVATE) and lc.change(Transition.TRANSITION_CLEANUP)
            rss.append(memory_mb(proc.pid))
    print("RSS after each cycle (MB):", " ".join(f"{x:.0f}" for x in rss))
    assert rss[-1] <= 1.05 * rss[0], f"RSS grew from {rss[0]:.0f} MB to {rss[-1]:.0f} MB"


def test_plain_and_managed_nodes_give_the_same_answers(ros, namespace, observed_pair):
    """The same pair, the same method: the same prediction, point for point."""
    context, executor = ros
    door = observed_pair("door", 3, [Q1], [Q2])
    nodes = {
        "plain": PartMotionNode(context=context, namespace=f"{namespace}_plain"),
        "managed": ManagedPartMotionNode(context=context, namespace=f"{namespace}_managed"),
    }
    for node in nodes.values():
        executor.add_node(node)
    assert nodes["managed"].trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert nodes["managed"].trigger_activate() == TransitionCallbackReturn.SUCCESS
    answers = {}
    for kind in nodes:
        client = Client(ros, f"{namespace}_{kind}")
        r = client.serve(door)
        assert r.success, r.message
        r = client.call(client.predict, PredictCloud.Request(positions=[0.0, 0.65, 1.5]))
        assert r.success, r.message
        answers[kind] = np.stack([read_xyz(c).points for c in r.clouds])
    assert answers["plain"].shape == (3, len(door.clouds[0]), 3)
    np.testing.assert_array_equal(answers["plain"], answers["managed"])
