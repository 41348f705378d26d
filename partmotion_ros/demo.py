"""`make demo`: the main job end to end over DDS.

Starts the installed partmotion_node in its own process, publishes two frames of a laptop lid being
opened (synthesised by our generator, with joint states at the same stamps), waits for the pair,
calls ~/predict for several poses, and writes the predicted clouds (.ply) and a PNG of inputs,
predictions and ground truth; prints the end-point error and EMD beside the identity baseline's.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
import trimesh
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2

from partmotion.srv import PredictCloud
from partmotion_core.data.observe import ObservationConfig, moved_positions, observe, random_placement
from partmotion_core.data.procedural import make_object
from partmotion_core.data.render import prediction_sheet
from partmotion_core.metrics import emd
from partmotion_core.predictor import DEFAULT_METHOD, METHODS
from partmotion_ros.pointcloud2 import create_cloud, read_xyz


def spin_until(executor, predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
        if predicate():
            return True
    return False


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--node", default=str(Path(__file__).resolve().parents[1] / "install/partmotion/lib/partmotion/partmotion_node"))
    p.add_argument("--category", default="laptop", help="a procedural category (the learned model is best on laptop, stapler, scissors)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help="the node's method")
    args = p.parse_args(argv)
    if not Path(args.node).is_file():
        print(f"partmotion-demo: error: {args.node} not found; run `make setup` first", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)

    obj = make_object(args.category, args.seed)
    lo, hi = obj.limits[:, 0], obj.limits[:, 1]
    poses = [lo + 0.15 * (hi - lo), lo + 0.6 * (hi - lo)]
    queries = [lo + f * (hi - lo) for f in (0.0, 0.35, 0.8, 1.0)]
    rng = np.random.default_rng(args.seed)
    placement = random_placement(rng)
    cfg = ObservationConfig(points=2048)
    frames = [observe(obj, q, placement, cfg, rng) for q in poses]
    truths = [moved_positions(obj, frames[0], poses[0], q, placement) for q in queries]
    samples = [observe(obj, q, placement, cfg, rng).points for q in queries]
    names = [j.name for j in obj.movable_joints]

    node_args = ["--ros-args", "-p", f"method:={args.method}"]
    node_proc = subprocess.Popen([args.node, *node_args], env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rclpy.init()
    node = Node("partmotion_demo")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    status = {}
    node.create_subscription(DiagnosticArray, "/partmotion_node/status",
                             lambda m: status.update({v.key: v.value for v in m.status[0].values}), 10)
    cloud_pub = node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
    joint_pub = node.create_publisher(JointState, "joint_states", 10)
    client = node.create_client(PredictCloud, "/partmotion_node/predict")
    try:
        if not client.wait_for_service(timeout_sec=60):
            raise RuntimeError("partmotion_node did not come up")
        spin_until(executor, lambda: cloud_pub.get_subscription_count() > 0, 20)
        for k, (frame, q) in enumerate(zip(frames, poses)):
            stamp = node.get_clock().now().to_msg()
            js = JointState(name=names, position=[float(v) for v in q])
            js.header.stamp = stamp
            joint_pub.publish(js)
            spin_until(executor, lambda: False, 0.1)
            cloud_pub.publish(create_cloud(frame.points.astype(np.float32), "camera", stamp))
            spin_until(executor, lambda: False, 0.2)
        if not spin_until(executor, lambda: status.get("pair ready") == "True", 60):
            raise RuntimeError(f"no frame pair became ready (status: {status})")
        future = client.call_async(PredictCloud.Request(joint_names=names, positions=np.concatenate(queries).tolist()))
        if not spin_until(executor, future.done, 60):
            raise RuntimeError("~/predict did not answer")
        response = future.result()
        if not response.success:
            raise RuntimeError(f"~/predict failed: {response.message}")
    except RuntimeError as e:
        print(f"partmotion-demo: error: {e}", file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        node_proc.send_signal(signal.SIGINT)
        try:
            node_proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            node_proc.kill()

    preds = [read_xyz(c).points.astype(np.float64) for c in response.clouds]
    scale = float(np.ptp(np.concatenate([f.points for f in frames]), axis=0).max())
    moving = obj.link_mover[frames[0].draw.link] >= 0
    print(f"{obj.name}: frames at {[float(q[0]) for q in poses]} {names}; errors ×100 of the object's extent "
          f"({scale:.2f} m)\n")
    who = args.method
    print(f"| φ3 | EPE moving ({who}) | EPE moving (identity) | EMD ({who}) | EMD (identity) | EMD floor |")
    print("| --- | --- | --- | --- | --- | --- |")
    for q, pred, truth, sample, cloud in zip(queries, preds, truths, samples, response.clouds):
        e = lambda a: np.linalg.norm(a - truth, axis=1)[moving].mean() / scale * 100  # noqa: E731
        m = lambda a: emd(a, sample) / scale * 100  # noqa: E731
        print(f"| {float(q[0]):.2f} | {e(pred):.2f} | {e(frames[0].points):.2f} | {m(pred):.2f} | {m(frames[0].points):.2f} | {m(truth):.2f} |")
        trimesh.PointCloud(pred).export(args.out / f"predicted_{float(q[0]):.2f}.ply")
    both = np.concatenate([f.points for f in frames])
    c = (both.min(0) + both.max(0)) / 2
    canon = lambda x: (x - c) / scale  # noqa: E731
    q_n = len(queries)
    rows = {"points1": np.repeat(canon(frames[0].points)[None], q_n, 0), "points2": np.repeat(canon(frames[1].points)[None], q_n, 0),
            "labels1": np.repeat(np.where(moving, 0, -1)[None], q_n, 0),
            "labels2": np.repeat(np.where(obj.link_mover[frames[1].draw.link] >= 0, 0, -1)[None], q_n, 0),
            "pose1": np.repeat([poses[0]], q_n, 0), "pose2": np.repeat([poses[1]], q_n, 0), "pose3": np.array(queries),
            "joint_mask": np.ones((q_n, len(names)), bool), "object_id": np.array([obj.name] * q_n),
            "target1": np.stack([canon(t) for t in truths])}
    prediction_sheet(rows, {who: np.stack([canon(x) for x in preds])}, args.out / "demo.png", list(range(q_n)))
    print(f"\nwrote {len(preds)} predicted clouds (.ply) and pictures to {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
