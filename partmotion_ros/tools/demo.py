"""`make demo`: the main job end to end over DDS.

Starts the installed partmotion_node in its own process, publishes two frames of a laptop lid being
opened (synthesised by our generator, with joint states at the same stamps), waits for the pair,
calls ~/predict for several poses and ~/articulation, and writes the predicted clouds (.ply), a PNG
of inputs, predictions and ground truth, and a PNG of the joints (the node's markers and labelled
cloud beside the truth); prints the end-point error and EMD beside the identity baseline's, and
the joints' errors.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rclpy
import trimesh
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2
from visualization_msgs.msg import Marker, MarkerArray

from partmotion.srv import GetArticulation, PredictCloud
from partmotion_core.data.articulated import ArticulatedObject
from partmotion_core.data.observe import ObservationConfig, moved_positions, observe, random_placement
from partmotion_core.data.procedural import make_object
from partmotion_core.data.render import articulation_sheet, prediction_sheet
from partmotion_core.fit.joints import PRISMATIC
from partmotion_core.metrics import axis_error_deg, emd, line_distance, part_iou
from partmotion_core.predictor import DEFAULT_METHOD, METHODS
from partmotion_ros.articulation_msgs import SWEEP_STEPS, far_corner
from partmotion_ros.pointcloud2 import create_cloud, read_field, read_xyz
from partmotion_ros.tools.harness import INSTALLED_NODE, installed_node


def spin_until(executor, predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
        if predicate():
            return True
    return False


@dataclass
class Scene:
    """One procedural object seen at two poses, the poses asked about, and the truth there."""

    obj: ArticulatedObject
    placement: np.ndarray  # object to sensor
    poses: list[np.ndarray]  # the two frames' joint positions
    frames: list  # their Observations
    queries: list[np.ndarray]
    truths: list[np.ndarray]  # where the first frame's points go at each query
    samples: list[np.ndarray]  # a fresh observation at each query (the EMD's reference)

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.obj.movable_joints]


def make_scene(category: str, seed: int) -> Scene:
    obj = make_object(category, seed)
    lo, hi = obj.limits[:, 0], obj.limits[:, 1]
    poses = [lo + 0.15 * (hi - lo), lo + 0.6 * (hi - lo)]
    queries = [lo + f * (hi - lo) for f in (0.0, 0.35, 0.8, 1.0)]
    rng = np.random.default_rng(seed)
    placement = random_placement(rng)
    cfg = ObservationConfig(points=2048)
    frames = [observe(obj, q, placement, cfg, rng) for q in poses]
    truths = [moved_positions(obj, frames[0], poses[0], q, placement) for q in queries]
    samples = [observe(obj, q, placement, cfg, rng).points for q in queries]
    return Scene(obj, placement, poses, frames, queries, truths, samples)


def send_frames(executor, node: Node, cloud_pub, joint_pub, scene: Scene) -> None:
    """The scene's frames, each cloud a moment after its joint state."""
    for frame, q in zip(scene.frames, scene.poses):
        stamp = node.get_clock().now().to_msg()
        js = JointState(name=scene.names, position=[float(v) for v in q])
        js.header.stamp = stamp
        joint_pub.publish(js)
        spin_until(executor, lambda: False, 0.1)
        cloud_pub.publish(create_cloud(frame.points.astype(np.float32), "camera", stamp))
        spin_until(executor, lambda: False, 0.2)


def call(executor, client, request, service: str):
    """The service's successful answer; RuntimeError naming it when it fails or does not answer."""
    future = client.call_async(request)
    if not spin_until(executor, future.done, 60):
        raise RuntimeError(f"{service} did not answer")
    response = future.result()
    if not response.success:
        raise RuntimeError(f"{service} failed: {response.message}")
    return response


def ask_node(executable: Path, method: str, scene: Scene):
    """Start the node, send it the two frames, ask ~/predict for the queries and ~/articulation:
    (the predicted clouds, the GetArticulation response, the last MarkerArray). RuntimeError with
    one sentence when a step does not happen."""
    with installed_node("partmotion_node", {"method": method}, executable=executable):
        rclpy.init()
        node = Node("partmotion_demo")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        status = {}
        node.create_subscription(
            DiagnosticArray,
            "/partmotion_node/status",
            lambda m: status.update({v.key: v.value for v in m.status[0].values}),
            10,
        )
        cloud_pub = node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        joint_pub = node.create_publisher(JointState, "joint_states", 10)
        client = node.create_client(PredictCloud, "/partmotion_node/predict")
        joints_client = node.create_client(GetArticulation, "/partmotion_node/articulation")
        markers: list[MarkerArray] = []
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        node.create_subscription(
            MarkerArray, "/partmotion_node/articulation_markers", markers.append, latched
        )
        try:
            if not client.wait_for_service(timeout_sec=60):
                raise RuntimeError("partmotion_node did not come up")
            spin_until(executor, lambda: cloud_pub.get_subscription_count() > 0, 20)
            send_frames(executor, node, cloud_pub, joint_pub, scene)
            if not spin_until(executor, lambda: status.get("pair ready") == "True", 60):
                raise RuntimeError(f"no frame pair became ready (status: {status})")
            request = PredictCloud.Request(
                joint_names=scene.names, positions=np.concatenate(scene.queries).tolist()
            )
            response = call(executor, client, request, "~/predict")
            joints = call(executor, joints_client, GetArticulation.Request(), "~/articulation")
            if not spin_until(executor, lambda: bool(markers), 10):
                raise RuntimeError("the joint markers did not come")
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
    return [read_xyz(c).points.astype(np.float64) for c in response.clouds], joints, markers[-1]


def report_predictions(scene: Scene, preds: list[np.ndarray], who: str, out: Path) -> None:
    """Print each query's errors beside the identity's, write the clouds (.ply) and demo.png."""
    frames, obj = scene.frames, scene.obj
    scale = float(np.ptp(np.concatenate([f.points for f in frames]), axis=0).max())
    moving = obj.link_mover[frames[0].draw.link] >= 0
    print(
        f"{obj.name}: frames at {[float(q[0]) for q in scene.poses]} {scene.names}; errors ×100 of the "
        f"object's extent ({scale:.2f} m)\n"
    )
    print(f"| φ3 | EPE moving ({who}) | EPE moving (identity) | EMD ({who}) | EMD (identity) | EMD floor |")
    print("| --- | --- | --- | --- | --- | --- |")
    for q, pred, truth, sample in zip(scene.queries, preds, scene.truths, scene.samples):
        e = lambda a: np.linalg.norm(a - truth, axis=1)[moving].mean() / scale * 100
        m = lambda a: emd(a, sample) / scale * 100
        print(
            f"| {float(q[0]):.2f} | {e(pred):.2f} | {e(frames[0].points):.2f} | {m(pred):.2f} | "
            f"{m(frames[0].points):.2f} | {m(truth):.2f} |"
        )
        trimesh.PointCloud(pred).export(out / f"predicted_{float(q[0]):.2f}.ply")
    both = np.concatenate([f.points for f in frames])
    c = (both.min(0) + both.max(0)) / 2
    canon = lambda x: (x - c) / scale
    q_n = len(scene.queries)
    rows = {
        "points1": np.repeat(canon(frames[0].points)[None], q_n, 0),
        "points2": np.repeat(canon(frames[1].points)[None], q_n, 0),
        "labels1": np.repeat(np.where(moving, 0, -1)[None], q_n, 0),
        "labels2": np.repeat(np.where(obj.link_mover[frames[1].draw.link] >= 0, 0, -1)[None], q_n, 0),
        "pose1": np.repeat([scene.poses[0]], q_n, 0),
        "pose2": np.repeat([scene.poses[1]], q_n, 0),
        "pose3": np.array(scene.queries),
        "joint_mask": np.ones((q_n, len(scene.names)), bool),
        "object_id": np.array([obj.name] * q_n),
        "target1": np.stack([canon(t) for t in scene.truths]),
    }
    prediction_sheet(rows, {who: np.stack([canon(x) for x in preds])}, out / "demo.png", list(range(q_n)))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--node", type=Path, default=INSTALLED_NODE, help="the node's executable")
    p.add_argument(
        "--category",
        default="laptop",
        help="a procedural category (the learned model is best on laptop, stapler, scissors)",
    )
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD, help="the node's method")
    args = p.parse_args(argv)
    if not args.node.is_file():
        print(f"partmotion-demo: error: {args.node} not found; run `make setup` first", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    scene = make_scene(args.category, args.seed)
    try:
        preds, joints, markers = ask_node(args.node, args.method, scene)
    except RuntimeError as e:
        print(f"partmotion-demo: error: {e}", file=sys.stderr)
        return 1
    report_predictions(scene, preds, args.method, args.out)
    draw_joints(scene, joints, markers, args.method, args.out / "joints.png")
    print(f"\nwrote {len(preds)} predicted clouds (.ply) and pictures to {args.out}/")
    return 0


def draw_joints(scene: Scene, joints, markers: MarkerArray, who: str, out: Path) -> None:
    """Print each joint's errors and draw the node's markers and labelled cloud beside the truth
    (the true axis through its part, the true sweep of that part's far corner)."""
    obj, frame, poses, placement = scene.obj, scene.frames[0], scene.poses, scene.placement
    points = frame.points
    true_labels = obj.link_mover[frame.draw.link] + 1  # 0 static, j + 1 moved by joint j
    estimated = read_field(joints.segmentation, "label").astype(int)
    axes, pivots = obj.joint_frames(poses[0])
    axes, pivots = axes @ placement[:3, :3].T, pivots @ placement[:3, :3].T + placement[:3, 3]
    extent = float(np.ptp(points, axis=0).max())
    print("\n| joint | type | axis error ° | pivot to true axis (×100 of extent) | part IoU | rate |")
    print("| --- | --- | --- | --- | --- | --- |")
    names = [j.name for j in obj.movable_joints]
    truth = []
    for jt in joints.joints:
        k = names.index(jt.name)
        axis = np.array([jt.axis.x, jt.axis.y, jt.axis.z])
        pivot = np.array([jt.pivot.x, jt.pivot.y, jt.pivot.z])
        print(
            f"| {jt.name} | {jt.type} | {axis_error_deg(axis, axes[k]):.2f} | "
            f"{100 * line_distance(pivot, pivots[k], axes[k]) / extent:.2f} | "
            f"{part_iou(estimated == k + 1, true_labels == k + 1):.3f} | {jt.rate:.3f} |"
        )
    for k, name in enumerate(names):
        part = points[true_labels == k + 1]
        if not len(part):
            continue
        centre = pivots[k] + axes[k] * ((part.mean(0) - pivots[k]) @ axes[k])
        kind = "prismatic" if obj.movable_joints[k].type == PRISMATIC else "revolute"
        corner = far_corner(points, true_labels == k + 1, kind, axes[k], pivots[k])
        # over the node's range: the observed one and as much again either side (max_extrapolation 1)
        reach = abs(poses[1][k] - poses[0][k])
        sweep = []
        for q in np.linspace(
            min(poses[0][k], poses[1][k]) - reach, max(poses[0][k], poses[1][k]) + reach, SWEEP_STEPS
        ):
            pose = np.array(poses[0], float)
            pose[k] = q
            sweep.append(moved_positions(obj, frame, poses[0], pose, placement)[corner])
        length = float(np.ptp(part, axis=0).max())
        ends = np.stack([centre - 0.5 * length * axes[k], centre + 0.5 * length * axes[k]])
        truth += [(ends, "axis", ""), (np.array(sweep), "sweep", ""), (ends[1:], "text", f"{name} (truth)")]
    drawn = []
    for m in markers.markers[1:]:  # the first one clears the previous pair's
        line = np.array([[q.x, q.y, q.z] for q in m.points])
        if m.type == Marker.ARROW:
            drawn.append((line, "axis", ""))
        elif m.type == Marker.LINE_STRIP:
            drawn.append((line, "sweep", ""))
        elif m.type == Marker.TEXT_VIEW_FACING:
            drawn.append(
                (np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]]), "text", m.text)
            )
    articulation_sheet(
        points,
        [(f"{who}: ~/articulation_markers, ~/segmentation", estimated, drawn), ("truth", true_labels, truth)],
        out,
    )


if __name__ == "__main__":
    sys.exit(main())
