"""The committed bags: offline replay with accuracy floors, live replay over DDS, bad bags."""

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField
from std_srvs.srv import Trigger

from partmotion.srv import PredictCloud
from partmotion_core.predictor import HybridPredictor, Predictor, ScrewFitPredictor
from partmotion_ros.intake import stamp_ns
from partmotion_ros.node import PartMotionNode
from partmotion_ros.pointcloud2 import read_xyz
from partmotion_ros.tools.bag import cli as bag_cli
from partmotion_ros.tools.bag.mcap import BagMessage, bag_info, read_bag, write_bag
from partmotion_ros.tools.bag.player import play, rclpy_qos
from partmotion_ros.tools.bag.record import CLOUD_TOPIC, JOINT_TOPIC, Recording, record_synthetic
from partmotion_ros.tools.bag.replay import evaluate_bag, format_bag_report, read_ground_truth, replay_pairs
from partmotion_ros.tools.harness import wait_for

BAGS = Path(__file__).resolve().parent.parent / "bags"
BUNDLED = sorted(p.name for p in BAGS.iterdir() if (p / "metadata.yaml").is_file())

# Moving-part EPE as a fraction of the identity's, averaged over each bag's five queries, for
# every method: bags/README.md gives the measured values; each floor here is that value plus a
# margin of 0.05 (0.1 for the model on clouds unlike its training data).
FLOORS = {
    "door": {"hybrid": 0.10, "model": 0.21, "screw-fit": 0.11},
    "drawer": {"hybrid": 0.34, "model": 0.44, "screw-fit": 1.05},
    "fridge_two_doors": {"hybrid": 0.70, "model": 0.92, "screw-fit": 2.46},
    "laptop_partial": {"hybrid": 0.18, "model": 0.25, "screw-fit": 0.18},
    "microwave_joint_rate": {"hybrid": 0.13, "model": 0.39, "screw-fit": 0.13},
    "oven_noisy": {"hybrid": 0.11, "model": 0.45, "screw-fit": 0.10},
    "cabinet_one_door": {"hybrid": 0.10, "model": 0.42, "screw-fit": 0.15},
    "door_moving_camera": {"hybrid": 0.09, "model": 0.20, "screw-fit": 0.09},
}


@pytest.fixture(scope="module")
def predictor():
    return Predictor.load()


@pytest.fixture(scope="module")
def predictors(predictor):
    """Every method, the model loaded once."""
    return {"hybrid": HybridPredictor(predictor), "model": predictor, "screw-fit": ScrewFitPredictor()}


def test_bundled_bags_are_listed_small_and_cover_the_cases():
    assert set(BUNDLED) == set(FLOORS)
    readme = (BAGS / "README.md").read_text()
    assert all(f"`{name}`" in readme for name in BUNDLED)
    assert sum(f.stat().st_size for f in BAGS.rglob("*") if f.is_file()) <= 10 * 2**20
    kinds = {
        name: json.loads(next(read_bag(BAGS / name, ["/ground_truth/description"])).msg.data)
        for name in BUNDLED
    }
    assert {"door", "table", "laptop", "refrigerator"} <= {k["category"] for k in kinds.values()}
    assert "prismatic" in kinds["drawer"]["joint_types"]
    assert len(kinds["fridge_two_doors"]["joint_names"]) == 2
    assert (
        len(kinds["cabinet_one_door"]["joint_names"]) == 1
        and len(kinds["cabinet_one_door"]["joint_limits"]) == 1
    )
    joint_counts = {n: bag_info(BAGS / n).topics[JOINT_TOPIC].count for n in BUNDLED}
    cloud_counts = {n: bag_info(BAGS / n).topics[CLOUD_TOPIC].count for n in BUNDLED}
    assert any(joint_counts[n] != cloud_counts[n] for n in BUNDLED)  # a bag with its own joint-state rate


def test_recording_one_part_of_a_cabinet(tmp_path):
    d = record_synthetic(tmp_path / "c", Recording("cabinet", seed=11, frames=3, points=512, open_joint=2))
    assert d["joint_names"] == ["part_2_hinge"] and d["joint_types"] == ["revolute"]
    assert all(len(q) == 1 for q in d["query_poses"] + d["frame_poses"] + [d["reference_pose"]])
    states = [m.msg for m in read_bag(tmp_path / "c", [JOINT_TOPIC])]
    assert (
        all(list(s.name) == ["part_2_hinge"] for s in states)
        and states[0].position[0] < states[-1].position[0]
    )
    gt = read_ground_truth(tmp_path / "c")
    reference = read_xyz(next(read_bag(tmp_path / "c", [CLOUD_TOPIC])).msg).points
    moving = gt.labels == 0
    assert 0.02 < moving.mean() < 0.3 and set(np.unique(gt.labels)) == {-1, 0}
    for target in gt.targets:  # the other five parts stay closed; the door swings out
        np.testing.assert_allclose(target[~moving], reference[~moving], atol=1e-5)
        assert np.linalg.norm(target[moving] - reference[moving], axis=1).max() > 0.05
    with pytest.raises(ValueError, match="not one of the 6 movable joints"):
        record_synthetic(tmp_path / "x", Recording("cabinet", seed=11, frames=2, points=64, open_joint=6))


def test_a_cabinet_publishing_every_joint_is_scored_on_the_one_that_opened(tmp_path, predictors):
    one = Recording("cabinet", seed=11, frames=3, points=512, open_joint=2)
    record_synthetic(tmp_path / "one", one)
    d = record_synthetic(tmp_path / "all", replace(one, publish_all=True))
    assert len(d["joint_names"]) == 6 and all(len(q) == 6 for q in d["query_poses"])
    states = [m.msg for m in read_bag(tmp_path / "all", [JOINT_TOPIC])]
    assert all(len(s.name) == 6 for s in states)
    assert set(np.unique(read_ground_truth(tmp_path / "all").labels)) == {-1, 2}
    a, b = (
        evaluate_bag(tmp_path / "one", predictors, with_emd=False),
        evaluate_bag(tmp_path / "all", predictors, with_emd=False),
    )
    assert a["held_joints"] == [] and b["held_joints"] == [n for n in d["joint_names"] if n != "part_2_hinge"]
    assert "held" not in format_bag_report(a) and "held (did not move): part_0" in format_bag_report(b)
    for method in ("hybrid", "model", "screw-fit", "identity"):  # the five held joints change nothing
        for metric, value in a["methods"][method].items():
            # PTE: None on hinges
            expected = None if value is None else pytest.approx(value, rel=1e-6, abs=1e-9)
            assert b["methods"][method][metric] == expected, (method, metric)
    with pytest.raises(ValueError, match="publish_all needs open_joint"):
        record_synthetic(tmp_path / "x", Recording("cabinet", seed=11, frames=2, points=64, publish_all=True))


def test_recording_is_reproducible(tmp_path):
    rec = Recording("laptop", seed=5, frames=3, points=256)
    record_synthetic(tmp_path / "a", rec)
    record_synthetic(tmp_path / "b", rec)
    a, b = list(read_bag(tmp_path / "a")), list(read_bag(tmp_path / "b"))
    assert [(m.topic, m.stamp_ns) for m in a] == [(m.topic, m.stamp_ns) for m in b]
    for x, y in zip(a, b):
        if isinstance(x.msg, PointCloud2):
            assert bytes(x.msg.data) == bytes(y.msg.data)


@pytest.mark.parametrize("name", BUNDLED)
def test_offline_replay_pairs_the_recorded_frames(name):
    truth = read_ground_truth(BAGS / name).description
    result = replay_pairs(BAGS / name)
    assert result.problems == [] and result.counts["dropped_bad"] == 0
    first, second = result.pair
    assert first.stamp_ns == truth["reference_stamp_ns"]
    # joint states at their own rate are the nearest ones, not the cloud's exact pose
    tol = 1e-9 if truth["recording"]["joint_rate_hz"] is None else 0.02
    np.testing.assert_allclose(first.pose, truth["frame_poses"][0], atol=tol)
    np.testing.assert_allclose(second.pose, truth["frame_poses"][-1], atol=tol)


@pytest.mark.parametrize(
    "name,methods",
    [("door", ("hybrid",))] + [pytest.param(n, tuple(FLOORS[n]), marks=pytest.mark.eval) for n in BUNDLED],
)
def test_offline_replay_meets_the_floors(name, methods, predictors):
    """The default method on one bag; `make eval`: every bag, every method."""
    report = evaluate_bag(BAGS / name, {k: predictors[k] for k in methods}, with_emd=False)
    m = report["methods"]
    for method in methods:
        floor = FLOORS[name][method]
        ratio = m[method]["epe_moving"] / m["identity"]["epe_moving"]
        assert ratio <= floor, f"{name}, {method}: moving-part EPE {ratio:.2f} x identity, floor {floor}"
    assert sum(report["extrapolated"]) == 2


def test_player_keeps_the_recorded_qos():
    topics = bag_info(BAGS / "door").topics
    assert rclpy_qos(topics[CLOUD_TOPIC].qos).reliability == ReliabilityPolicy.BEST_EFFORT
    assert rclpy_qos(topics["/ground_truth/description"].qos).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert rclpy_qos(topics[JOINT_TOPIC].qos).reliability == ReliabilityPolicy.RELIABLE


@pytest.mark.parametrize(
    "name,method", [("laptop_partial", "model"), ("door", "hybrid"), ("door_moving_camera", "hybrid")]
)
def test_live_replay_matches_offline(ros, namespace, predictors, name, method):
    """Play a bag into a running node, ask ~/predict for the ground-truth poses: the answer is the
    offline replay's prediction, as accurate against the truth, in the first cloud's frame and
    stamp; ~/status says how the camera moved (registered, where it did)."""
    context, executor = ros
    node = PartMotionNode(
        context=context,
        namespace=namespace,
        parameter_overrides=[
            Parameter("cloud_topic", value=CLOUD_TOPIC),
            Parameter("joint_state_topic", value=JOINT_TOPIC),
            Parameter("method", value=method),
            # the moving camera's bag holds whole clouds, as the parameter's description says to tell
            # (with "sensor" its pair's fit is at 0.13x the identity, 0.04x told: docs/camera.md)
            Parameter("viewpoint", value="unknown" if name == "door_moving_camera" else "sensor"),
        ],
    )
    player = Node("partmotion_test_player", context=context, namespace=namespace)
    statuses = []
    player.create_subscription(DiagnosticArray, "partmotion_node/status", statuses.append, 10)
    client = player.create_client(PredictCloud, "partmotion_node/predict")
    reset = player.create_client(Trigger, "partmotion_node/reset")
    executor.add_node(node)
    executor.add_node(player)
    assert client.wait_for_service(timeout_sec=20)
    gt = read_ground_truth(BAGS / name)
    last_stamp = gt.description["reference_stamp_ns"] + int(
        (len(gt.description["frame_poses"]) - 1) / gt.description["recording"]["rate_hz"] * 1e9
    )
    for _ in range(3):  # best-effort clouds: replay if one was lost
        play(BAGS / name, player, rate=4.0, topics=[CLOUD_TOPIC, JOINT_TOPIC], wait_for_subscribers_s=10)
        stamps = (gt.description["reference_stamp_ns"], last_stamp)
        if wait_for(
            lambda: node.pair is not None and (node.pair.first.stamp_ns, node.pair.second.stamp_ns) == stamps,
            20,
        ):
            break
        done = reset.call_async(Trigger.Request())  # a cloud was lost: start over
        assert wait_for(done.done, 20)
    first, second = node.pair.first, node.pair.second
    assert first.stamp_ns == gt.description["reference_stamp_ns"] and second.stamp_ns == last_stamp

    request = PredictCloud.Request(
        joint_names=gt.description["joint_names"], positions=gt.poses.reshape(-1).tolist()
    )
    future = client.call_async(request)
    assert wait_for(future.done, 60)
    response = future.result()
    assert response.success, response.message
    assert response.extrapolated == [False, False, False, True, True]
    assert all(
        c.header.frame_id == first.frame_id and stamp_ns(c.header.stamp) == first.stamp_ns
        for c in response.clouds
    )
    live = np.stack([read_xyz(c).points for c in response.clouds])
    moved = (
        "sensor_poses" in gt.description
        and np.abs(np.array(gt.description["sensor_poses"][-1]) - np.eye(4)).max() > 0
    )
    assert wait_for(lambda: any(_camera(m) for m in statuses), 10)
    assert _camera(statuses[-1]).startswith("registered" if moved else "still")

    offline_predictor = predictors[method]
    # the node's viewpoint: each cloud frame's origin is its sensor, or unknown
    sensor = None if name == "door_moving_camera" else np.zeros(3)
    offline = offline_predictor.predict(
        offline_predictor.encode(
            first.points, first.pose, second.points, second.pose, viewpoint1=sensor, viewpoint2=sensor
        ),
        gt.poses,
    )
    np.testing.assert_allclose(live, offline, atol=1e-4)
    moving = gt.labels >= 0
    epe = np.linalg.norm(live - gt.targets, axis=-1)[:, moving].mean()
    identity = np.linalg.norm(first.points[None] - gt.targets, axis=-1)[:, moving].mean()
    assert epe <= FLOORS[name][method] * identity


def _camera(status: DiagnosticArray) -> str:
    """The camera entry of a ~/status message ('' before a pair)."""
    return next((kv.value for s in status.status for kv in s.values if kv.key == "camera"), "")


# -- bad bags: one clear sentence, exit status 1, no traceback ---------------------------------
def run_cli(capsys, *args) -> str:
    assert bag_cli.main([str(a) for a in args]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("partmotion-bag: error: ") and "Traceback" not in err and len(err.splitlines()) == 1
    return err


def test_truncated_bag(tmp_path, capsys):
    bag = tmp_path / "cut"
    shutil.copytree(BAGS / "door", bag)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    err = run_cli(capsys, "eval", bag, "--no-emd")
    assert "damaged" in err or "cannot open" in err


def test_bag_without_joint_states(tmp_path, capsys):
    keep = [m for m in read_bag(BAGS / "door") if m.topic != JOINT_TOPIC]
    topics = {
        t: (type(next(m.msg for m in keep if m.topic == t)), "reliable") for t in {m.topic for m in keep}
    }
    write_bag(tmp_path / "nojoints", topics, keep)
    assert JOINT_TOPIC in run_cli(capsys, "eval", tmp_path / "nojoints", "--no-emd")


def test_bag_with_clouds_in_an_unexpected_layout(tmp_path, capsys):
    def relabel(m: BagMessage) -> BagMessage:
        if m.topic != CLOUD_TOPIC:
            return m
        msg = m.msg
        msg.fields = [
            PointField(name=n, offset=f.offset, datatype=f.datatype, count=f.count)
            for n, f in zip("abc", msg.fields)
        ]
        return BagMessage(m.topic, m.stamp_ns, msg)

    messages = [relabel(m) for m in read_bag(BAGS / "door")]
    kinds = {m.topic: type(m.msg) for m in messages}
    write_bag(tmp_path / "layout", {t: (k, "reliable") for t, k in kinds.items()}, messages)
    err = run_cli(capsys, "eval", tmp_path / "layout", "--no-emd")
    assert "never yields a frame pair" in err and "has no x/y/z field" in err


def test_not_a_bag(tmp_path, capsys):
    assert "not a rosbag2 directory" in run_cli(capsys, "info", tmp_path)
    assert "not a rosbag2 directory" in run_cli(capsys, "play", tmp_path / "missing")


def test_info_prints_topics_and_counts(capsys):
    assert bag_cli.main(["info", str(BAGS / "microwave_joint_rate")]) == 0
    out = capsys.readouterr().out
    assert "/camera/points" in out and "best_effort" in out and "duration" in out
    assert f" {bag_info(BAGS / 'microwave_joint_rate').topics[JOINT_TOPIC].count} " in out
