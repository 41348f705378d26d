"""From PointCloud2 and JointState messages to frame pairs: what the node and the bag tools share.

Each cloud is read (NaN points dropped), checked against the target frame, cropped, cut to the
plausible workspace (max_range from the sensor), thinned to max_points (so the work per pair is
bounded), paired with the joint state nearest in time and offered to the two-frame buffer. A cloud
is paired once a joint state at or after its stamp has arrived (until then the nearest one is not
known: on a busy machine a cloud's own joint state often comes after it), or when more than
PENDING_CLOUDS clouds wait. A live node and an offline replay of a bag feed messages in the same
order through this class, so they pair the same frames.
"""

from __future__ import annotations

from collections import Counter, deque

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState, PointCloud2

from partmotion_core.predictor import MAX_JOINT_POSITION, MIN_POINTS
from partmotion_ros.pairing import Frame, JointPairer, TwoFrameBuffer
from partmotion_ros.pointcloud2 import CloudFormatError, read_xyz

# Defaults of the node's parameters, shared with the offline replay. The pair is renewed with the
# newest frame as the part moves on, so min_pose_delta only gates the first pair: small enough for
# a drawer's first centimetres (metres) as for a door's first degrees (radians).
SYNC_TOLERANCE = 0.05  # s
MIN_POSE_DELTA = 0.05  # joint units
MAX_POINTS = 100_000  # per cloud; more are thinned evenly (64 answers of this size stay under 0.3 GB)
MAX_RANGE = 20.0  # m from the sensor: farther points are no object a robot is about to open
MAX_RESPONSE_POINTS = 2_000_000  # per ~/predict answer, queries x points per cloud (20 clouds of MAX_POINTS)
MAX_EXTRAPOLATION = 1.0  # queries up to this many |φ2 - φ1| outside the observed poses are answered
PENDING_CLOUDS = 8  # clouds that may wait for a later joint state (a quarter second of a 30 Hz camera)


class CloudDropped(ValueError):
    """A cloud that cannot be used; the message says why in one sentence."""


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time as integer nanoseconds; ValueError for a nanosec of a second or more."""
    if not 0 <= int(stamp.nanosec) < 1_000_000_000:
        raise ValueError(f"stamp nanosec {stamp.nanosec} is not below one second (10^9)")
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_msg(ns: int) -> Time:
    """Integer nanoseconds as builtin_interfaces/Time."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class FrameIntake:
    """Pairs clouds with joint states and keeps the current frame pair.

    crop: (lower corner, upper corner) in the cloud frame, or None. target_frame: when not empty,
    clouds in any other frame are dropped (there is no tf lookup; the node works in the cloud's frame).
    max_points, max_range, max_position: the bounds above (the node's parameters of those names).
    """

    def __init__(
        self,
        sync_tolerance: float,
        min_pose_delta: float,
        joint_names: list[str] | None = None,
        target_frame: str = "",
        crop: tuple[np.ndarray, np.ndarray] | None = None,
        max_points: int = MAX_POINTS,
        max_range: float = MAX_RANGE,
        max_position: float = MAX_JOINT_POSITION,
    ):
        self.pairer = JointPairer(sync_tolerance, joint_names or None, max_position=max_position)
        self.buffer = TwoFrameBuffer(min_pose_delta)
        self.target_frame = target_frame
        self.crop = crop
        self.max_points, self.max_range = max_points, max_range
        self.counts: Counter[str] = Counter(
            clouds=0, dropped_unsynced=0, dropped_bad=0, clouds_thinned=0, points_out_of_range=0
        )
        # (stamp, frame id, points), arrival order
        self._pending: deque[tuple[int, str, np.ndarray]] = deque()

    def joint_state(self, msg: JointState) -> tuple[Frame, Frame] | None:
        """Record a joint state; the new pair when a waiting cloud, paired now, completes or renews
        it. ValueError (one sentence) if the joint state does not fit the selected joints."""
        self.pairer.add_joint_state(stamp_ns(msg.header.stamp), list(msg.name), list(msg.position))
        return self._pair_pending()

    def points(self, msg: PointCloud2) -> tuple[int, np.ndarray]:
        """The cloud's stamp and its points, read, checked, cropped, cut to max_range and thinned to
        max_points; CloudDropped (one sentence) for a cloud that cannot be used."""
        try:
            points = read_xyz(msg).points
        except CloudFormatError as e:
            raise CloudDropped(str(e)) from None
        if self.target_frame and msg.header.frame_id != self.target_frame:
            raise CloudDropped(f"frame '{msg.header.frame_id}' is not target_frame '{self.target_frame}'")
        stamp = stamp_ns(msg.header.stamp)
        if self.crop is not None:
            lo, hi = self.crop
            points = points[np.all((points >= lo) & (points <= hi), axis=1)]
        near = np.einsum("ij,ij->i", points, points, dtype=np.float64) <= self.max_range**2
        if not near.all():
            self.counts["points_out_of_range"] += int((~near).sum())
            points = points[near]
        if len(points) < MIN_POINTS:
            raise CloudDropped(
                f"{len(points)} finite points within max_range {self.max_range:g} m (and the crop box), "
                f"fewer than {MIN_POINTS}"
            )
        if len(points) > self.max_points:
            self.counts["clouds_thinned"] += 1
            points = points[np.linspace(0, len(points) - 1, self.max_points).astype(np.int64)]
        return stamp, points.astype(np.float64)

    def cloud(self, msg: PointCloud2) -> tuple[Frame, Frame] | None:
        """Take a cloud; the new (reference, second) pair when it, or a cloud that waited, completes
        or renews it. Counts every cloud; raises CloudDropped (counted as bad) for a cloud that
        cannot be used."""
        self.counts["clouds"] += 1
        try:
            stamp, points = self.points(msg)
        except (CloudDropped, ValueError) as e:
            self.counts["dropped_bad"] += 1
            raise CloudDropped(str(e)) from None
        self._pending.append((stamp, msg.header.frame_id, points))
        return self._pair_pending(force=len(self._pending) > PENDING_CLOUDS)

    def flush(self) -> tuple[Frame, Frame] | None:
        """Pair every waiting cloud with the joint states known now (the end of a bag)."""
        renewed = None
        while self._pending:
            renewed = self._pair_pending(force=True) or renewed
        return renewed

    def _pair_pending(self, force: bool = False) -> tuple[Frame, Frame] | None:
        """Pair the waiting clouds, oldest first, while a joint state at or after the oldest's
        stamp is known; force: pair the oldest in any case. The newest renewed pair, or None."""
        renewed = False
        while self._pending and (force or self.pairer.latest_ns >= self._pending[0][0]):
            force = False
            stamp, frame_id, points = self._pending.popleft()
            pose = self.pairer.pose_at(stamp)
            if pose is None:
                self.counts["dropped_unsynced"] += 1
                continue
            renewed = self.buffer.offer(Frame(stamp, frame_id, points, pose)) or renewed
        return (self.buffer.reference, self.buffer.second) if renewed else None

    @property
    def pair(self) -> tuple[Frame, Frame] | None:
        return (self.buffer.reference, self.buffer.second) if self.buffer.ready else None

    def reset(self) -> None:
        """Forget the frame pair and the waiting clouds (joint-state history stays: it is still valid)."""
        self.buffer.clear()
        self._pending.clear()
