"""Encoding a frame pair off the executor: the job, the immutable encoded pair, the worker thread.

The node hands each new pair to the worker as a `Job` (the frames and a snapshot of the settings
the encode reads, taken under the node's lock); the worker encodes the newest job, builds the
pair's joint messages and hands back one `EncodedPair`, which the node swaps in under the lock.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from partmotion.msg import ArticulatedJoint
from partmotion_core.predictor import FitState, Method, PairState
from partmotion_ros.articulation_msgs import (
    SWEEP_STEPS,
    articulation_markers,
    far_corner,
    joint_msgs,
    segmentation_cloud,
)
from partmotion_ros.intake import stamp_msg
from partmotion_ros.pairing import Frame, moved_joints
from partmotion_ros.parameters import Settings


@dataclass(frozen=True)
class Job:
    """A pair to encode, and the method that encodes it. generation: the node's at the hand-over
    (a later ~/reset, deactivate or cleanup bumps it, and the finished encode is discarded)."""

    predictor: Method
    first: Frame
    second: Frame
    names: tuple[str, ...]  # every observed joint, in the order of the frames' poses
    settings: Settings
    generation: int


@dataclass(frozen=True)
class EncodedPair:
    """Everything the node answers from, for one frame pair."""

    state: PairState | FitState
    first: Frame
    second: Frame
    names: tuple[str, ...]  # every observed joint
    moved: np.ndarray  # per observed joint: did it move between the frames (the others are held)
    bound: float  # the min_pose_delta that split moved from held joints (a later change cannot move it)
    joints: list[ArticulatedJoint]  # the moving joints found
    segmentation: PointCloud2  # the first cloud labelled by joint
    markers: MarkerArray
    encode_ms: float

    @property
    def moving_names(self) -> list[str]:
        return [n for n, m in zip(self.names, self.moved) if m]


def encode(job: Job) -> EncodedPair:
    """Encode the job's pair on the joints that moved and build its joint messages."""
    predictor, first, second, s = job.predictor, job.first, job.second, job.settings
    types = s.types(job.names)
    moved = moved_joints(first, second, s.min_pose_delta)
    t = time.perf_counter()
    state = predictor.encode(
        first.points,
        first.pose[moved],
        second.points,
        second.pose[moved],
        prismatic=[t for t, m in zip(types, moved) if m],
        viewpoint1=s.sensor,
        viewpoint2=s.sensor,
    )
    ms = (time.perf_counter() - t) * 1000
    names = [n for n, m in zip(job.names, moved) if m]
    found = predictor.articulation(state)
    stamp = stamp_msg(first.stamp_ns)
    labels = found[0].labels if found else np.zeros(len(state.cloud1), int)
    return EncodedPair(
        state=state,
        first=first,
        second=second,
        names=job.names,
        moved=moved,
        bound=s.min_pose_delta,
        joints=joint_msgs(found, names),
        segmentation=segmentation_cloud(state.cloud1, labels, first.frame_id, stamp),
        markers=articulation_markers(
            found, names, state.cloud1, _sweeps(state, found, job, moved), first.frame_id, stamp
        ),
        encode_ms=ms,
    )


def _sweeps(state, found, job: Job, moved: np.ndarray) -> dict[int, np.ndarray]:
    """Per joint, its part's far corner predicted across the range ~/predict answers (the observed
    one widened by max_extrapolation)."""
    a, b = job.first.pose[moved], job.second.pose[moved]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    reach = job.settings.max_extrapolation * (hi - lo)
    sweeps = {}
    for jm in found:
        corner = far_corner(state.cloud1, jm.labels == jm.joint + 1, jm.type, jm.axis, jm.pivot)
        if corner is not None:
            poses = np.repeat(a[None], SWEEP_STEPS, axis=0)
            poses[:, jm.joint] = np.linspace(
                lo[jm.joint] - reach[jm.joint], hi[jm.joint] + reach[jm.joint], SWEEP_STEPS
            )
            sweeps[jm.joint] = job.predictor.predict(state, poses)[:, corner]
    return sweeps


class EncodeWorker:
    """One thread, for the node's lifetime, that encodes the newest job handed to it. done(job,
    pair, error) is called from the thread after each encode: the pair, or None and the error in
    one sentence. One thread for every method a managed node loads in turn: glibc gives each new
    thread a heap arena of its own, so a thread per configure grew the resident memory with
    every cycle (docs/design.md)."""

    def __init__(self, done: Callable[[Job, EncodedPair | None, str], None]):
        self._done = done
        self._jobs: queue.Queue[Job | None] = queue.Queue(maxsize=1)
        self._thread = threading.Thread(target=self._loop, name="partmotion-encode", daemon=True)
        self._thread.start()

    def submit(self, job: Job | None) -> None:
        """Hand over a job (None: stop after the current encode); one still waiting is replaced.
        Called under the node's lock, so submits do not interleave."""
        self.discard()
        self._jobs.put(job)

    def discard(self) -> None:
        """Drop the job still waiting, if any."""
        try:
            self._jobs.get_nowait()
        except queue.Empty:
            pass

    def join(self, timeout: float) -> None:
        self._thread.join(timeout)

    def _loop(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                pair, error = encode(job), ""
            except Exception as e:  # a failed encode must not kill the worker
                pair, error = None, f"encoding failed: {e}"
            self._done(job, pair, error)
