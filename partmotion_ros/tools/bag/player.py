"""Publish a bag into a live ROS graph with its recorded timing (there is no `ros2 bag play` here).

Each topic is published with the QoS its recorder offered (from the bag's metadata), so a
best-effort sensor stream stays best-effort and a latched topic stays transient-local.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosReliability

from partmotion_ros.tools.bag.mcap import BagError, bag_info, message_class, read_bag


def rclpy_qos(offered: Qos | None) -> QoSProfile:
    """The rclpy profile for a recorded QoS (reliable, volatile, depth 10 when none was recorded)."""
    qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST)
    if offered is not None:
        qos.depth = max(1, int(offered.depth))
        qos.reliability = (
            ReliabilityPolicy.BEST_EFFORT
            if offered.reliability == QosReliability.BEST_EFFORT
            else ReliabilityPolicy.RELIABLE
        )
        qos.durability = (
            DurabilityPolicy.TRANSIENT_LOCAL
            if offered.durability == QosDurability.TRANSIENT_LOCAL
            else DurabilityPolicy.VOLATILE
        )
    return qos


def play(
    path: str | Path,
    node: Node,
    rate: float = 1.0,
    topics: Iterable[str] | None = None,
    wait_for_subscribers_s: float = 0.0,
) -> int:
    """Publish the bag's messages (all topics, or the given ones) at their recorded times scaled by
    1/rate; returns how many were published. Waits up to wait_for_subscribers_s for every topic to
    have a subscriber first, so the first messages are not lost to discovery."""
    if rate <= 0:
        raise BagError("rate must be positive")
    info = bag_info(path)
    chosen = list(info.topics) if topics is None else list(topics)
    unknown = [t for t in chosen if t not in info.topics]
    if unknown:
        raise BagError(
            f"bag {path} has no topic {', '.join(unknown)}; its topics are {', '.join(sorted(info.topics))}"
        )
    pubs = {
        t: node.create_publisher(message_class(info.topics[t].msgtype), t, rclpy_qos(info.topics[t].qos))
        for t in chosen
    }
    deadline = time.monotonic() + wait_for_subscribers_s
    while time.monotonic() < deadline and not all(p.get_subscription_count() > 0 for p in pubs.values()):
        time.sleep(0.02)
    if wait_for_subscribers_s > 0:
        # matching is two-sided: let the subscribers' side finish
        time.sleep(min(0.5, wait_for_subscribers_s))
    start_wall, start_log, count = time.monotonic(), None, 0
    for m in read_bag(path, chosen):
        start_log = m.stamp_ns if start_log is None else start_log
        delay = start_wall + (m.stamp_ns - start_log) / 1e9 / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        pubs[m.topic].publish(m.msg)
        count += 1
    return count
