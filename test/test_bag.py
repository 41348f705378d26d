"""rosbag2 MCAP write -> read round trips with real rclpy messages."""

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState, PointCloud2

from partmotion_ros.pointcloud2 import create_cloud, read_xyz
from partmotion_ros.tools.bag.mcap import BagError, BagMessage, bag_info, read_bag, write_bag

TOPICS = {"points": (PointCloud2, "sensor"), "joint_states": (JointState, "reliable")}


def stamp(ns: int) -> Time:
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def make_frames(n=100, points=300, seed=0):
    rng = np.random.default_rng(seed)
    clouds, joints, messages = [], [], []
    for i in range(n):
        ns = 1_700_000_000 * 10**9 + i * 33_333_333
        pts = rng.normal(size=(points, 3)).astype(np.float32)
        q = rng.uniform(-1, 1, size=2)
        clouds.append(pts)
        joints.append(q)
        messages.append(BagMessage("points", ns, create_cloud(pts, "camera", stamp(ns))))
        js = JointState(name=["door", "drawer"], position=q.tolist())
        js.header.stamp = stamp(ns)
        messages.append(BagMessage("joint_states", ns, js))
    return clouds, joints, messages


def test_bag_roundtrip_100_clouds_and_joint_states(tmp_path):
    clouds, joints, messages = make_frames()
    path = write_bag(tmp_path / "rt", TOPICS, messages)

    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 200
    assert all(f.endswith(".mcap") and (path / f).is_file() for f in meta["relative_file_paths"])
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in meta["topics_with_message_count"]
    }
    assert qos["points"][0]["reliability"] in (2, "best_effort")

    info = bag_info(path)
    assert info.topics["points"].msgtype == "sensor_msgs/msg/PointCloud2"
    assert info.topics["joint_states"].count == 100
    assert info.duration_s == pytest.approx(99 * 0.033333333)

    got = list(read_bag(path))
    assert [(m.topic, m.stamp_ns) for m in got] == [(m.topic, m.stamp_ns) for m in messages]
    for i, m in enumerate(got[0::2]):
        assert m.msg.header.frame_id == "camera"
        assert m.msg.header.stamp == messages[2 * i].msg.header.stamp
        np.testing.assert_array_equal(read_xyz(m.msg).points, clouds[i])
    for i, m in enumerate(got[1::2]):
        assert list(m.msg.name) == ["door", "drawer"]
        np.testing.assert_array_equal(np.array(m.msg.position), joints[i])


def test_topic_filter_and_missing_topic(tmp_path):
    _, _, messages = make_frames(n=3, points=10)
    path = write_bag(tmp_path / "f", TOPICS, messages)
    assert {m.topic for m in read_bag(path, ["joint_states"])} == {"joint_states"}
    with pytest.raises(BagError, match="no topic tf"):
        list(read_bag(path, ["tf"]))


def test_not_a_bag_and_existing_path_errors(tmp_path):
    with pytest.raises(BagError, match="not a rosbag2 directory"):
        bag_info(tmp_path)
    _, _, messages = make_frames(n=1, points=5)
    write_bag(tmp_path / "x", TOPICS, messages)
    with pytest.raises(BagError, match="already exists"):
        write_bag(tmp_path / "x", TOPICS, messages)
    write_bag(tmp_path / "x", TOPICS, messages, overwrite=True)
    assert bag_info(tmp_path / "x").message_count == 2
