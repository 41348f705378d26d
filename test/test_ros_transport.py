"""Real rclpy over real DDS: PointCloud2 through a topic, PredictCloud through a service."""

import threading

import numpy as np
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2

from partmotion.srv import PredictCloud
from partmotion_ros.node import PartMotionNode
from partmotion_ros.pointcloud2 import create_cloud, read_field, read_xyz
from partmotion_ros.tools.harness import wait_for


def test_pointcloud2_over_dds_is_bit_exact(ros):
    context, executor = ros
    talker, listener = Node("talker", context=context), Node("listener", context=context)
    received, got = [], threading.Event()

    def on_cloud(msg):
        received.append(msg)
        got.set()

    listener.create_subscription(PointCloud2, "cloud_rt", on_cloud, qos_profile_sensor_data)
    pub = talker.create_publisher(PointCloud2, "cloud_rt", qos_profile_sensor_data)
    executor.add_node(talker)
    executor.add_node(listener)

    rng = np.random.default_rng(7)
    pts = rng.normal(size=(5000, 3)).astype(np.float32)
    pts[::97] = np.nan
    intensity = rng.random(5000).astype(np.float32)
    msg = create_cloud(pts, "sensor", talker.get_clock().now().to_msg(), extra={"intensity": intensity})
    assert wait_for(lambda: pub.get_subscription_count() > 0)
    # Best-effort QoS: publish until one arrives.
    assert wait_for(lambda: pub.publish(msg) or got.wait(0.1), timeout=20)

    back = received[0]
    assert back.header.frame_id == "sensor"
    ours, theirs = read_xyz(msg), read_xyz(back)
    assert theirs.dropped == ours.dropped == len(pts[::97])
    assert theirs.points.tobytes() == ours.points.tobytes()
    assert read_field(back, "intensity").tobytes() == intensity.tobytes()


def test_predict_cloud_service_roundtrip(ros, namespace):
    context, executor = ros
    from rclpy.parameter import Parameter

    server = PartMotionNode(
        context=context, namespace=namespace, parameter_overrides=[Parameter("method", value="screw-fit")]
    )
    client_node = Node("client", context=context, namespace=namespace)
    executor.add_node(server)
    executor.add_node(client_node)
    client = client_node.create_client(PredictCloud, "partmotion_node/predict")
    assert client.wait_for_service(timeout_sec=15)
    request = PredictCloud.Request(joint_names=["hinge"], positions=[0.1, 0.5])
    future = client.call_async(request)
    assert wait_for(future.done)
    response = future.result()
    assert response.success is False
    assert response.message.startswith("no frame pair is ready")
    assert list(response.clouds) == []
