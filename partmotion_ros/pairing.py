"""Frame pairing without ROS: clouds matched to joint states by time, and the two-frame buffer.

The node and the offline bag tools use the same classes, so a bag replayed offline pairs its
frames exactly as the live node does.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Frame:
    """One observed frame: a cloud with the part pose it was taken at."""

    stamp_ns: int
    frame_id: str
    points: np.ndarray  # (N, 3)
    pose: np.ndarray  # (J,) in the order of JointPairer.joint_names


class JointPairer:
    """Keeps recent joint states; gives the pose nearest in time to a cloud, within a tolerance."""

    def __init__(
        self,
        tolerance_s: float,
        joint_names: list[str] | None = None,
        history: int = 512,
        max_position: float = float("inf"),
    ):
        self.tolerance_ns = int(tolerance_s * 1e9)
        self.max_position = max_position  # |φ| beyond this (rad or m) is no joint's position: refused
        self.joint_names = list(joint_names) if joint_names else None  # None: take the first JointState's
        self.history = history
        self._stamps: list[int] = []  # sorted
        self._poses: list[np.ndarray] = []

    def add_joint_state(self, stamp_ns: int, names: list[str], positions) -> None:
        """Record a joint state; raises ValueError (one sentence) if it lacks a selected joint,
        names one twice or gives a position that is not finite or beyond max_position."""
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"joint state names {', '.join(twice)} more than once")
        if self.joint_names is None:
            if not names:
                raise ValueError("the joint state names no joints")
            self.joint_names = list(names)
        index = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.joint_names if n not in index]
        if missing:
            raise ValueError(f"joint state lacks joint(s) {', '.join(missing)}")
        if len(positions) != len(names):
            raise ValueError(f"joint state has {len(names)} names but {len(positions)} positions")
        pose = np.array([positions[index[n]] for n in self.joint_names], dtype=np.float64)
        if not np.isfinite(pose).all():
            raise ValueError("joint state positions are not finite")
        far = np.flatnonzero(np.abs(pose) > self.max_position)
        if far.size:
            k = int(far[0])
            raise ValueError(
                f"joint state position of {self.joint_names[k]}, {pose[k]:g}, is beyond the plausible "
                f"±{self.max_position:g} (max_joint_position)"
            )
        k = bisect.bisect(self._stamps, stamp_ns)  # sorted even if messages arrive out of order
        self._stamps.insert(k, stamp_ns)
        self._poses.insert(k, pose)
        if len(self._stamps) > self.history:
            del self._stamps[0], self._poses[0]

    @property
    def latest_ns(self) -> int:
        """The newest joint state's stamp; -1 before the first."""
        return self._stamps[-1] if self._stamps else -1

    def pose_at(self, stamp_ns: int) -> np.ndarray | None:
        """The pose whose stamp is nearest to stamp_ns, or None if none lies within the tolerance."""
        if not self._stamps:
            return None
        stamps = np.fromiter(self._stamps, dtype=np.int64)
        k = int(np.argmin(np.abs(stamps - stamp_ns)))
        return self._poses[k].copy() if abs(int(stamps[k]) - stamp_ns) <= self.tolerance_ns else None

    def clear(self) -> None:
        self._stamps.clear()
        self._poses.clear()


@dataclass
class TwoFrameBuffer:
    """A reference frame and the newest frame whose pose differs from it by at least min_pose_delta
    (largest absolute joint difference, joint units)."""

    min_pose_delta: float
    reference: Frame | None = None
    second: Frame | None = None
    frame_changes: int = field(default=0)

    def offer(self, frame: Frame) -> bool:
        """Take a frame; True when it completes or renews the pair (time to encode again)."""
        if self.reference is None:
            self.reference = frame
            return False
        if frame.pose.shape != self.reference.pose.shape:
            raise ValueError("the frame's joint count differs from the reference frame's")
        if frame.frame_id != self.reference.frame_id:
            self.frame_changes += 1
        if np.max(np.abs(frame.pose - self.reference.pose)) >= self.min_pose_delta:
            self.second = frame
            return True
        return False

    @property
    def ready(self) -> bool:
        return self.reference is not None and self.second is not None

    def clear(self) -> None:
        self.reference = self.second = None
        self.frame_changes = 0


def moved_joints(first: Frame, second: Frame, min_pose_delta: float) -> np.ndarray:
    """(J,) bool: the joints that moved by at least min_pose_delta between a pair's two frames.

    The others are held (a cabinet publishing every door while one opens): the pair shows nothing
    of their motion, so it is encoded on the moved joints, and queries keep the held ones still."""
    return np.abs(second.pose - first.pose) >= min_pose_delta


def held_joint_error(
    poses: np.ndarray, first: Frame, moved: np.ndarray, min_pose_delta: float, names: list[str]
) -> str | None:
    """A sentence naming the held joints if any query (K, J) moves one farther than min_pose_delta
    (the bound the pair was split with) from where the first frame saw it; None if none does."""
    held = ~moved
    if not (np.abs(poses[:, held] - first.pose[held]) > min_pose_delta).any():
        return None
    still = [n for n, h in zip(names, held) if h]
    return (
        f"joint(s) {', '.join(still)} did not move between the two frames, so their motion cannot "
        f"be predicted; query them at their observed positions {first.pose[held].round(4).tolist()}"
    )


def check_queries(
    poses: np.ndarray,
    first: Frame,
    second: Frame,
    moved: np.ndarray,
    min_pose_delta: float,
    names: list[str],
    max_extrapolation: float,
) -> tuple[np.ndarray, str | None]:
    """Target poses (Q, J) against a pair, as the node and the offline replay both judge them:
    (Q,) bool, which lie outside the observed poses (extrapolated), and a sentence refusing them
    when one moves a held joint or lies farther outside than max_extrapolation x |φ2 - φ1| on a
    moved joint (None when all may be answered)."""
    a, b = first.pose[moved], second.pose[moved]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    q = poses[:, moved]
    outside = ((q < lo - 1e-9) | (q > hi + 1e-9)).any(axis=1)
    held = held_joint_error(poses, first, moved, min_pose_delta, names)
    if held is not None:
        return outside, held
    reach = max_extrapolation * (hi - lo)
    too_far = ((q < lo - reach - 1e-9) | (q > hi + reach + 1e-9)).any(axis=1)
    if too_far.any():
        k = int(np.flatnonzero(too_far)[0])
        return outside, (
            f"query {k} lies farther outside the observed poses [{lo}, {hi}] than "
            "max_extrapolation x |φ2 - φ1|; refused"
        )
    return outside, None
