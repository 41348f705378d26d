"""`make soak`: the installed node under a long stream, per method (printed, not a timed test).

A door swings open and shut in front of the node's sensor: `--frames` clouds of 2048 points at
`--rate` Hz, each with its joint state, so the pair renews at every frame and the worker encodes
without pause, while a client calls ~/predict at 20 Hz. Prints per method the node's RSS at one
minute and at the end, the growth between them, ~/predict's p50 / p99 latency, and the node's own
counts (encodes, discarded, errors, dropped clouds).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2

from partmotion.srv import PredictCloud
from partmotion_core.data.observe import ObservationConfig, observe, random_placement
from partmotion_core.data.procedural import make_object
from partmotion_core.predictor import METHODS
from partmotion_ros.pointcloud2 import create_cloud

NODE = Path(__file__).resolve().parents[1] / "install/partmotion/lib/partmotion/partmotion_node"
ANGLES = np.linspace(0.1, 1.2, 12)  # the swing; frames go up and down it


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"process {pid} has no VmRSS")


def soak(method: str, frames: int, rate: float) -> dict:
    obj = make_object("door", 2)
    rng = np.random.default_rng(0)
    placement = random_placement(rng)
    clouds = [create_cloud(observe(obj, [q], placement, ObservationConfig(points=2048), rng).points.astype(np.float32), "camera")
              for q in ANGLES]
    name = f"partmotion_soak_{os.getpid()}"
    proc = subprocess.Popen([str(NODE), "--ros-args", "-r", f"__node:={name}", "-p", f"method:={method}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ))
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = MultiThreadedExecutor(context=context)
    node = Node("partmotion_soak_client", context=context)
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    status: dict[str, str] = {}
    node.create_subscription(DiagnosticArray, f"/{name}/status",
                             lambda m: status.update({v.key: v.value for v in m.status[0].values}), 10)
    cloud_pub = node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
    joint_pub = node.create_publisher(JointState, "joint_states", 50)
    client = node.create_client(PredictCloud, f"/{name}/predict")
    latencies, failures, stop = [], [0], threading.Event()

    def call_predict():
        while not stop.is_set():
            try:  # the middle of the current pair's poses: always a pose the node should answer
                query = (json.loads(status["first pose"])[0] + json.loads(status["second pose"])[0]) / 2
            except (KeyError, ValueError, IndexError):
                time.sleep(0.05)  # no pair yet
                continue
            t = time.perf_counter()
            future = client.call_async(PredictCloud.Request(positions=[query]))
            while not future.done() and not stop.is_set():
                time.sleep(0.0005)
            if future.done():
                if future.result().success:
                    latencies.append(time.perf_counter() - t)
                else:
                    failures[0] += 1
            time.sleep(0.05)

    try:
        if not client.wait_for_service(timeout_sec=60):
            raise RuntimeError("the node did not come up")
        while cloud_pub.get_subscription_count() == 0:
            time.sleep(0.05)
        caller = threading.Thread(target=call_predict, daemon=True)
        caller.start()
        t0, rss_1min = time.monotonic(), None
        for k in range(frames):
            i = k % (2 * len(ANGLES) - 2)
            i = i if i < len(ANGLES) else 2 * len(ANGLES) - 2 - i
            stamp = node.get_clock().now().to_msg()
            js = JointState(name=["door_hinge"], position=[float(ANGLES[i])])
            js.header.stamp = stamp
            joint_pub.publish(js)
            clouds[i].header.stamp = stamp
            cloud_pub.publish(clouds[i])
            if rss_1min is None and time.monotonic() - t0 >= 60:
                rss_1min = rss_mb(proc.pid)
            time.sleep(max(0.0, t0 + (k + 1) / rate - time.monotonic()))
        time.sleep(2)
        stop.set()
        caller.join(timeout=10)
        rss_end = rss_mb(proc.pid)
    finally:
        stop.set()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        spin.join(timeout=10)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    ms = np.array(latencies) * 1000
    return {"method": method, "frames": frames, "seconds": time.monotonic() - t0,
            "rss_1min": rss_1min, "rss_end": rss_end, "predict_p50": float(np.percentile(ms, 50)) if len(ms) else None,
            "predict_p99": float(np.percentile(ms, 99)) if len(ms) else None, "answers": len(ms), "refused": failures[0],
            "status": dict(status), **{k: status.get(k, "?") for k in ("encodes", "encodes discarded", "encode errors", "dropped bad", "dropped unsynced")}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-soak", description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=10_000)
    p.add_argument("--rate", type=float, default=30.0, help="clouds per second")
    p.add_argument("--methods", nargs="*", choices=METHODS, default=list(METHODS))
    args = p.parse_args(argv)
    if not NODE.is_file():
        print(f"partmotion-soak: error: {NODE} not found; run `make setup` first", file=sys.stderr)
        return 1
    if args.frames < 1 or args.rate <= 0:
        print("partmotion-soak: error: --frames and --rate must be positive", file=sys.stderr)
        return 1
    print(f"| method | frames | s | RSS at 1 min | RSS at end | growth | predict p50 / p99 | answers | refused | encodes | "
          "discarded | encode errors | dropped bad / unsynced |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for method in args.methods:
        try:
            r = soak(method, args.frames, args.rate)
        except RuntimeError as e:
            print(f"partmotion-soak: error: {e}", file=sys.stderr)
            return 1
        first = r["rss_1min"]
        growth = "-" if first is None else f"{100 * (r['rss_end'] - first) / first:+.1f} %"
        lat = "-" if r["predict_p50"] is None else f"{r['predict_p50']:.1f} / {r['predict_p99']:.1f} ms"
        print(f"| {method} | {r['frames']} | {r['seconds']:.0f} | {'-' if first is None else f'{first:.0f} MB'} | "
              f"{r['rss_end']:.0f} MB | {growth} | {lat} | {r['answers']} | {r['refused']} | {r['encodes']} | "
              f"{r['encodes discarded']} | {r['encode errors']} | {r['dropped bad']} / {r['dropped unsynced']} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
