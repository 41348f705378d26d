"""The node's benchmarks, against the installed node over DDS, per method (printed tables, never
timed tests): `make bench` runs the round trips, `make soak` the stream and the largest.

The round trips: a door's pairs encoded, each new frame's publication to its pair's labelled
cloud on ~/segmentation (the node's encode-to-ready) beside the predictor's own encode of the
same pair in this process; then ~/predict called 30 times for 1 and for 16 poses.

The stream: a door swings open and shut in front of the node's sensor, `--frames` clouds of 2048
points at `--rate` Hz, each with its joint state, so the pair renews at every frame and the worker
encodes without pause, while a client calls ~/predict at 20 Hz at the middle of the current pair.
Prints the node's RSS in the second minute and in the last (each the median of a sample a
second), ~/predict's p50 / p99 latency, and the node's own counts (encodes, discarded, errors,
dropped clouds).

The largest: two clouds of twice max_points points (thinned to max_points), then one ~/predict of
as many poses as max_response_points allows at every point; prints the node's peak RSS (VmHWM).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2

from partmotion.srv import PredictCloud
from partmotion_core.data.observe import ObservationConfig, observe, random_placement
from partmotion_core.data.procedural import make_object
from partmotion_core.predictor import METHODS
from partmotion_core.report import markdown_table
from partmotion_ros.intake import MAX_POINTS, MAX_RESPONSE_POINTS
from partmotion_ros.node import LATCHED
from partmotion_ros.pointcloud2 import create_cloud
from partmotion_ros.tools.harness import installed_node, memory_mb, spinning, wait_for

ANGLES = np.linspace(0.1, 1.2, 12)  # the swing; frames go up and down it


class Rig:
    """A client node beside an installed node named `name`: publishers, ~/predict, the status."""

    def __init__(self, ros, name: str):
        context, executor = ros
        self.node = Node("partmotion_soak_client", context=context)
        executor.add_node(self.node)
        self.status: dict[str, str] = {}
        self.node.create_subscription(
            DiagnosticArray,
            f"/{name}/status",
            lambda m: self.status.update({v.key: v.value for v in m.status[0].values}),
            10,
        )
        self.segmented: list[float] = []  # arrival times of ~/segmentation: one per encoded pair
        self.node.create_subscription(
            PointCloud2,
            f"/{name}/segmentation",
            lambda m: self.segmented.append(time.perf_counter()),
            LATCHED,
        )
        self.cloud_pub = self.node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        self.joint_pub = self.node.create_publisher(JointState, "joint_states", 50)
        self.predict = self.node.create_client(PredictCloud, f"/{name}/predict")
        if not self.predict.wait_for_service(timeout_sec=60):
            raise RuntimeError("the node did not come up")
        # both inputs matched before the first frame: a cloud whose joint state the node missed
        # makes no pair, and the bench would wait for an encode that never comes
        while self.cloud_pub.get_subscription_count() == 0 or self.joint_pub.get_subscription_count() == 0:
            time.sleep(0.05)

    def send(self, cloud: PointCloud2, q: float) -> None:
        stamp = self.node.get_clock().now().to_msg()
        js = JointState(name=["door_hinge"], position=[float(q)])
        js.header.stamp = cloud.header.stamp = stamp
        self.joint_pub.publish(js)
        self.cloud_pub.publish(cloud)

    def first_frame(self, cloud: PointCloud2, q: float, timeout: float = 60.0) -> None:
        """The first frame sent until the node's status shows it took it (a cloud counted, the
        joint named): one sent before discovery has matched both ways is lost, and no pair follows."""
        start = time.perf_counter()
        while time.perf_counter() - start < timeout:
            self.send(cloud, q)
            if wait_for(
                lambda: int(self.status.get("clouds", "0")) >= 1 and self.status.get("joint names"), 2.0
            ):
                return
        raise RuntimeError("the node took none of the first frames sent")

    def call(self, poses: list[float], timeout: float = 120.0) -> tuple[PredictCloud.Response | None, float]:
        t = time.perf_counter()
        future = self.predict.call_async(PredictCloud.Request(positions=poses))
        while not future.done() and time.perf_counter() - t < timeout:
            time.sleep(0.0005)
        return (future.result() if future.done() else None), time.perf_counter() - t


def door_clouds(points: int, angles) -> list[PointCloud2]:
    obj = make_object("door", 2)
    rng = np.random.default_rng(0)
    placement = random_placement(rng)
    cfg = ObservationConfig(points=points)
    return [
        create_cloud(observe(obj, [q], placement, cfg, rng).points.astype(np.float32), "camera")
        for q in angles
    ]


def soak(method: str, frames: int, rate: float) -> dict:
    clouds = door_clouds(2048, ANGLES)
    name = f"partmotion_soak_{os.getpid()}"
    latencies, refused, stop = [], [0], threading.Event()
    with installed_node(name, {"method": method}) as proc, spinning() as ros:
        rig = Rig(ros, name)

        def call_predict():
            while not stop.is_set():
                try:  # the middle of the current pair's poses: always a pose the node should answer
                    query = (
                        json.loads(rig.status["first pose"])[0] + json.loads(rig.status["second pose"])[0]
                    ) / 2
                except (KeyError, ValueError, IndexError):
                    time.sleep(0.05)  # no pair yet
                    continue
                response, seconds = rig.call([query], timeout=30)
                if response is not None and response.success:
                    latencies.append(seconds)
                else:
                    refused[0] += 1
                time.sleep(0.05)

        caller = threading.Thread(target=call_predict, daemon=True)
        caller.start()
        t0, rss = time.monotonic(), []  # (seconds, MB) once a second
        try:
            for k in range(frames):
                i = k % (2 * len(ANGLES) - 2)
                i = i if i < len(ANGLES) else 2 * len(ANGLES) - 2 - i
                rig.send(clouds[i], ANGLES[i])
                if k % round(rate) == 0:
                    rss.append((time.monotonic() - t0, memory_mb(proc.pid)))
                time.sleep(max(0.0, t0 + (k + 1) / rate - time.monotonic()))
            time.sleep(2)
        finally:
            stop.set()
            caller.join(timeout=40)
        seconds, status = time.monotonic() - t0, dict(rig.status)
    # RSS swings by ±30 MB from one encode to the next (the allocator), so each end of the run is
    # the median of a minute of samples: the second minute, and the last.
    t, mb = np.array(rss).T
    rss_1min = float(np.median(mb[(t >= 60) & (t < 120)])) if seconds >= 180 else None
    rss_end = float(np.median(mb[t >= t[-1] - 60]))
    ms = np.array(latencies) * 1000
    return {
        "method": method,
        "frames": frames,
        "seconds": seconds,
        "rss_1min": rss_1min,
        "rss_end": rss_end,
        "predict_p50": float(np.percentile(ms, 50)) if len(ms) else None,
        "predict_p99": float(np.percentile(ms, 99)) if len(ms) else None,
        "answers": len(ms),
        "refused": refused[0],
        **{
            k: status.get(k, "?")
            for k in ("encodes", "encodes discarded", "encode errors", "dropped bad", "dropped unsynced")
        },
    }


def largest(method: str) -> dict:
    """The node's peak memory after its largest input clouds and its largest answer."""
    clouds = door_clouds(2 * MAX_POINTS, (0.3, 1.0))  # larger ones get lost on the way (best effort, 16 MB)
    name = f"partmotion_largest_{os.getpid()}"
    queries = MAX_RESPONSE_POINTS // MAX_POINTS
    with installed_node(name, {"method": method}) as proc, spinning() as ros:
        rig = Rig(ros, name)
        idle = memory_mb(proc.pid)
        t = time.monotonic()
        while rig.status.get("pair ready") != "True" and time.monotonic() - t < 300:
            for cloud, q in zip(clouds, (0.3, 1.0)):  # best effort: sent again until the pair is there
                rig.send(cloud, q)
                time.sleep(0.5)
            time.sleep(5)
        response, seconds = rig.call(list(np.linspace(0.2, 1.1, queries)), timeout=300)
        points = (
            sum(c.width * c.height for c in response.clouds)
            if response is not None and response.success
            else 0
        )
        return {
            "method": method,
            "idle": idle,
            "peak": memory_mb(proc.pid, "VmHWM"),
            "points": points,
            "seconds": seconds,
            "message": "no answer" if response is None else response.message,
            "thinned": rig.status.get("clouds thinned", "?"),
        }


def round_trips(method: str, calls: int = 30) -> None:
    """~/predict round trips beside the predictor's own time, and encode-to-ready."""
    from partmotion_core.predictor import load_predictor
    from partmotion_ros.pointcloud2 import read_xyz

    angles = (0.3, 1.0, 0.8, 1.1, 0.7, 0.9, 1.2)  # each frame after the first renews the pair
    clouds = door_clouds(2048, angles)
    name = f"partmotion_bench_{os.getpid()}"
    with installed_node(name, {"method": method}), spinning() as ros:
        rig = Rig(ros, name)
        rig.first_frame(clouds[0], angles[0])
        ready = []
        for k in range(1, len(angles)):
            t = time.perf_counter()
            rig.send(clouds[k], angles[k])
            if not wait_for(lambda: len(rig.segmented) >= k, 120):
                raise RuntimeError(f"the {method} node did not encode the pair")
            ready.append(rig.segmented[k - 1] - t)
        p = load_predictor(method)
        points = [read_xyz(c).points for c in clouds]
        api = []
        origin = np.zeros(3)  # the node's default viewpoint: the cloud frame's origin is the sensor
        for k in range(1, len(angles)):  # the node's pairs: each frame with the one before
            t = time.perf_counter()
            state = p.encode(
                points[k - 1], angles[k - 1], points[k], angles[k], viewpoint1=origin, viewpoint2=origin
            )
            api.append(time.perf_counter() - t)
        node_ms, api_ms = np.median(ready[1:]) * 1000, np.median(api[1:]) * 1000  # the first pays warm-up
        rows = [
            ("a new frame published → its pair on ~/segmentation, p50", f"{node_ms:.0f} ms", "-"),
            ("the predictor's own encode of the same pairs, p50", f"{api_ms:.0f} ms", "-"),
            ("node encode-to-ready / API encode", f"{node_ms / api_ms:.2f}×", "≤ 1.5×"),
        ]  # state: the last pair, the one the node now answers from
        for n in (1, 16):
            poses = list(np.linspace(0.2, 1.1, n))
            rt, own = [], []
            for _ in range(calls):
                response, seconds = rig.call(poses)
                if response is None or not response.success:
                    raise RuntimeError(
                        f"~/predict failed: {'no answer' if response is None else response.message}"
                    )
                rt.append(seconds)
                t = time.perf_counter()
                p.predict(state, poses)
                own.append(time.perf_counter() - t)
            ms = lambda xs, q: f"{np.percentile(xs, q) * 1000:.1f}"
            rows.append(
                (f"~/predict round trip, {n} pose(s), p50 / p95", f"{ms(rt, 50)} / {ms(rt, 95)} ms", "-")
            )
            rows.append(
                (f"predictor alone, {n} pose(s), p50 / p95", f"{ms(own, 50)} / {ms(own, 95)} ms", "-")
            )
    markdown_table(f"Node over DDS, method {method} (the installed node, 2048-point clouds)", rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-node-bench", description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=10_000)
    p.add_argument("--rate", type=float, default=30.0, help="clouds per second")
    p.add_argument("--methods", nargs="*", choices=METHODS, default=list(METHODS))
    p.add_argument(
        "--only",
        choices=["round-trips", "stream", "largest"],
        nargs="*",
        default=["round-trips", "stream", "largest"],
    )
    args = p.parse_args(argv)
    if args.frames < 1 or args.rate <= 0:
        print("partmotion-node-bench: error: --frames and --rate must be positive", file=sys.stderr)
        return 1
    try:
        if "round-trips" in args.only:
            for method in args.methods:
                round_trips(method)
        if "stream" in args.only:
            print(
                "| method | frames | s | RSS, minute 2 | RSS, last minute | growth | predict p50 / p99 "
                "| answers | refused | encodes | discarded | encode errors | dropped bad / unsynced |"
            )
            print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
            for method in args.methods:
                r = soak(method, args.frames, args.rate)
                first = r["rss_1min"]
                growth = "-" if first is None else f"{100 * (r['rss_end'] - first) / first:+.1f} %"
                lat = (
                    "-" if r["predict_p50"] is None else f"{r['predict_p50']:.1f} / {r['predict_p99']:.1f} ms"
                )
                print(
                    f"| {method} | {r['frames']} | {r['seconds']:.0f} | "
                    f"{'-' if first is None else f'{first:.0f} MB'} | {r['rss_end']:.0f} MB | {growth} | "
                    f"{lat} | {r['answers']} | {r['refused']} | {r['encodes']} | {r['encodes discarded']} | "
                    f"{r['encode errors']} | {r['dropped bad']} / {r['dropped unsynced']} |",
                    flush=True,
                )
        if "largest" in args.only:
            print(
                "\n| method | clouds in | thinned | answer | s | RSS idle | peak RSS |\n| --- | --- | --- "
                "| --- | --- | --- | --- |"
            )
            for method in args.methods:
                r = largest(method)
                print(
                    f"| {method} | 2 x {2 * MAX_POINTS} points | {r['thinned']} | "
                    f"{r['points']} points ({r['message']}) | {r['seconds']:.1f} | "
                    f"{r['idle']:.0f} MB | {r['peak']:.0f} MB |",
                    flush=True,
                )
    except (RuntimeError, FileNotFoundError) as e:
        print(f"partmotion-node-bench: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
