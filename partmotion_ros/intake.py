"""From PointCloud2 and JointState messages to frame pairs: what the node and the bag tools share.

Each cloud is read (NaN points dropped), checked against the target frame, cropped, paired with
the joint state nearest in time and offered to the two-frame buffer. A live node and an offline
replay of a bag feed messages in the same order through this class, so they pair the same frames.
"""
from __future__ import annotations

from collections import Counter

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState, PointCloud2

from partmotion_core.predictor import MIN_POINTS
from partmotion_ros.pairing import Frame, JointPairer, TwoFrameBuffer
from partmotion_ros.pointcloud2 import CloudFormatError, read_xyz


# Defaults of the node's parameters, shared with the offline replay. The pair is renewed with the
# newest frame as the part moves on, so min_pose_delta only gates the first pair: small enough for
# a drawer's first centimetres (metres) as for a door's first degrees (radians).
SYNC_TOLERANCE = 0.05  # s
MIN_POSE_DELTA = 0.05  # joint units


class CloudDropped(ValueError):
    """A cloud that cannot be used; the message says why in one sentence."""


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_msg(ns: int) -> Time:
    """Integer nanoseconds as builtin_interfaces/Time."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class FrameIntake:
    """Pairs clouds with joint states and keeps the current frame pair.

    crop: (lower corner, upper corner) in the cloud frame, or None. target_frame: when not empty,
    clouds in any other frame are dropped (there is no tf lookup; the node works in the cloud's frame).
    """

    def __init__(self, sync_tolerance: float, min_pose_delta: float, joint_names: list[str] | None = None,
                 target_frame: str = "", crop: tuple[np.ndarray, np.ndarray] | None = None):
        self.pairer = JointPairer(sync_tolerance, joint_names or None)
        self.buffer = TwoFrameBuffer(min_pose_delta)
        self.target_frame = target_frame
        self.crop = crop
        self.counts: Counter[str] = Counter(clouds=0, dropped_unsynced=0, dropped_bad=0)

    def joint_state(self, msg: JointState) -> None:
        """Record a joint state; ValueError (one sentence) if it does not fit the selected joints."""
        self.pairer.add_joint_state(stamp_ns(msg.header.stamp), list(msg.name), list(msg.position))

    def frame(self, msg: PointCloud2) -> Frame | None:
        """The cloud as a paired Frame; None when no joint state lies within the sync tolerance.
        CloudDropped for a cloud that cannot be used."""
        try:
            points = read_xyz(msg).points
        except CloudFormatError as e:
            raise CloudDropped(str(e)) from None
        if self.target_frame and msg.header.frame_id != self.target_frame:
            raise CloudDropped(f"frame '{msg.header.frame_id}' is not target_frame '{self.target_frame}'")
        if self.crop is not None:
            lo, hi = self.crop
            points = points[np.all((points >= lo) & (points <= hi), axis=1)]
        if len(points) < MIN_POINTS:
            raise CloudDropped(f"{len(points)} finite points (after cropping), fewer than {MIN_POINTS}")
        stamp = stamp_ns(msg.header.stamp)
        pose = self.pairer.pose_at(stamp)
        return None if pose is None else Frame(stamp, msg.header.frame_id, points.astype(np.float64), pose)

    def cloud(self, msg: PointCloud2) -> tuple[Frame, Frame] | None:
        """Take a cloud; the new (reference, second) pair when this cloud completes or renews it.
        Counts every cloud; raises CloudDropped (counted as bad) for a cloud that cannot be used."""
        self.counts["clouds"] += 1
        try:
            frame = self.frame(msg)
            if frame is None:
                self.counts["dropped_unsynced"] += 1
                return None
            renewed = self.buffer.offer(frame)
        except (CloudDropped, ValueError) as e:
            self.counts["dropped_bad"] += 1
            raise CloudDropped(str(e)) from None
        return (self.buffer.reference, self.buffer.second) if renewed else None

    @property
    def pair(self) -> tuple[Frame, Frame] | None:
        return (self.buffer.reference, self.buffer.second) if self.buffer.ready else None

    def reset(self) -> None:
        """Forget the frame pair (joint-state history stays: it is still valid)."""
        self.buffer.clear()
