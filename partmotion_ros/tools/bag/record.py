"""Synthetic recordings: a robot watching an articulated object open, written as a rosbag2 MCAP bag.

Topics (the defaults; clouds in the sensor frame `camera_link`, which is not the object's frame):
  /camera/points                 sensor_msgs/PointCloud2, best-effort: the observed frames
  /joint_states                  sensor_msgs/JointState: the object's joints, at the cloud stamps
                                 or at a rate of their own
  /ground_truth/description      std_msgs/String (latched JSON): object, joints, query poses
  /ground_truth/query_poses      sensor_msgs/JointState: the query poses, in order
  /ground_truth/clouds           PointCloud2 per query: an independent sample of the object at it
  /ground_truth/reference_targets  PointCloud2 per query: the points of the first cloud (the
                                 reference frame a node pairs first) moved to that pose, in the
                                 same order, with a `label` field (joint index, -1 static, -2 outlier)

Every ground-truth message carries the reference cloud's stamp; the k-th message of each
ground-truth topic belongs to the k-th query pose.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Header, String

from partmotion_core.data.articulated import PRISMATIC, ArticulatedObject
from partmotion_core.data.observe import (
    ObservationConfig,
    moved_positions,
    observe,
    point_labels,
    random_camera,
    random_placement,
)
from partmotion_core.data.procedural import ALL_CATEGORIES, make_object
from partmotion_core.data.samples import sensor_motion
from partmotion_ros.intake import stamp_msg
from partmotion_ros.pointcloud2 import create_cloud
from partmotion_ros.tools.bag.mcap import BagWriter

CLOUD_TOPIC = "/camera/points"
JOINT_TOPIC = "/joint_states"
GT_DESCRIPTION = "/ground_truth/description"
GT_POSES = "/ground_truth/query_poses"
GT_CLOUDS = "/ground_truth/clouds"
GT_TARGETS = "/ground_truth/reference_targets"
SENSOR_FRAME = "camera_link"

# Query poses as fractions of each joint's range: three between the first and last frame, two beyond.
OPEN_FROM, OPEN_TO = 0.1, 0.6
QUERY_FRACTIONS = (0.2, 0.35, 0.5, 0.75, 0.9)


@dataclass(frozen=True)
class Recording:
    category: str
    seed: int = 0
    joints: int | None = None  # pick the first instance (seed, seed + 1, ...) with this many joints
    frames: int = 8
    rate_hz: float = 5.0  # clouds per second
    joint_rate_hz: float | None = None  # None: one joint state per cloud, at its stamp
    points: int = 2048
    partial: bool = False  # single view from one camera (the robot's head)
    noise: float = 0.0  # Gaussian sigma as a fraction of the object's extent
    outliers: float = 0.0
    latency_s: float = 0.03  # a cloud reaches the recorder this long after its stamp
    start_s: float = 1_700_000_000.0  # stamp of the first cloud
    # open only this movable joint, the others staying closed, and publish its state alone: a robot
    # opening one door of a cabinet knows that door's angle, not the other parts'
    open_joint: int | None = None
    # with open_joint, publish every joint's state all the same, the closed ones still at their lower
    # limits: a cabinet driver reporting all its doors while one of them opens
    publish_all: bool = False
    # (metres, degrees): the sensor moves steadily by this far in a random direction and turns by
    # this much about a random axis through itself from the first frame to the last (a head
    # following the handle); each cloud is in the sensor's frame at its stamp
    camera_motion: tuple[float, float] = (0.0, 0.0)


def find_object(
    category: str, seed: int, joints: int | None, tries: int = 200
) -> tuple[ArticulatedObject, int]:
    """The instance of `category` at `seed`, or the first after it with exactly `joints` movable joints."""
    if category not in ALL_CATEGORIES:
        raise ValueError(f"unknown category '{category}'; choose from {', '.join(ALL_CATEGORIES)}")
    for s in range(seed, seed + tries):
        obj = make_object(category, s)
        if joints is None or len(obj.movable_joints) == joints:
            return obj, s
    raise ValueError(
        f"no {category} with {joints} movable joint(s) among instances {seed}..{seed + tries - 1}"
    )


def _header(ns: int, frame: str = SENSOR_FRAME) -> Header:
    return Header(frame_id=frame, stamp=stamp_msg(ns))


def _joint_state(ns: int, names: list[str], q: np.ndarray) -> JointState:
    return JointState(header=_header(ns, ""), name=names, position=[float(v) for v in q])


@dataclass
class Opening:
    """The recording's motion: the active joints open together, each over its own range, linearly
    in time from OPEN_FROM to OPEN_TO; the other joints stay closed."""

    lo: np.ndarray
    hi: np.ndarray
    active: np.ndarray  # indices of the joints that open
    duration: float  # seconds from the first frame to the last

    def pose_at(self, fraction) -> np.ndarray:
        opened = self.lo + np.asarray(fraction)[..., None] * (self.hi - self.lo)
        return np.where(np.isin(np.arange(len(self.lo)), self.active), opened, self.lo)

    def pose_at_time(self, t_s: float) -> np.ndarray:
        return self.pose_at(OPEN_FROM + (OPEN_TO - OPEN_FROM) * np.clip(t_s / self.duration, 0.0, 1.0))


def _check_recording(rec: Recording, obj: ArticulatedObject) -> None:
    if rec.frames < 2:
        raise ValueError("a recording needs at least 2 frames")
    if rec.rate_hz <= 0 or (rec.joint_rate_hz is not None and rec.joint_rate_hz <= 0):
        raise ValueError("rates must be positive")
    n = len(obj.movable_joints)
    if rec.open_joint is not None and not 0 <= rec.open_joint < n:
        raise ValueError(f"open joint {rec.open_joint} is not one of the {n} movable joints of {obj.name}")
    if rec.publish_all and rec.open_joint is None:
        raise ValueError("publish_all needs open_joint (without it every joint is published already)")
    metres, degrees = rec.camera_motion
    if not (0 <= metres <= 2 and 0 <= degrees <= 90):
        raise ValueError("the camera motion is a distance of 0 to 2 m and an angle of 0 to 90 degrees")


def _sensor_poses(rec: Recording, rng: np.random.Generator, pivot: np.ndarray) -> np.ndarray:
    """(frames, 4, 4): each frame's sensor frame -> the first's, moving steadily by
    rec.camera_motion about pivot (the camera, or the sensor frame's origin) over the recording."""
    metres, degrees = rec.camera_motion
    if metres <= 0 and degrees <= 0:
        return np.repeat(np.eye(4)[None], rec.frames, axis=0)
    axis, direction = rng.normal(size=3), rng.normal(size=3)
    axis, direction = axis / np.linalg.norm(axis), direction / np.linalg.norm(direction)
    return np.stack(
        [
            sensor_motion(axis, degrees * f, direction * metres * f, pivot)
            for f in np.linspace(0, 1, rec.frames)
        ]
    )


def _sensor_messages(rec, opening, frames, frame_t, shown, names, t0) -> list[tuple[int, str, object]]:
    """(log time, topic, message) of every cloud (after rec.latency_s) and joint state (2 ms after
    its stamp; at the frames' stamps, or a stream of its own at rec.joint_rate_hz that starts
    before the first cloud and ends after the last)."""
    if rec.joint_rate_hz is None:
        joint_t = frame_t
    else:
        joint_t = np.arange(-0.2, opening.duration + 0.2, 1.0 / rec.joint_rate_hz)
    messages = []
    for t, obs in zip(frame_t, frames):
        ns = t0 + int(round(t * 1e9))
        cloud = create_cloud(obs.points.astype(np.float32), header=_header(ns))
        messages.append((ns + int(rec.latency_s * 1e9), CLOUD_TOPIC, cloud))
    for t in joint_t:
        ns = t0 + int(round(t * 1e9))
        messages.append(
            (ns + 2_000_000, JOINT_TOPIC, _joint_state(ns, names, opening.pose_at_time(t)[shown]))
        )
    return messages


def _truth_messages(rec, obj, placement, ref, q_ref, queries, shown, names, t0, start, rng):
    """From log time `start` on, per query pose: the pose, a fresh observation there, and where
    the reference frame's points go (labelled by the part that moves them)."""
    labels = point_labels(obj, ref).astype(np.int8)
    if rec.open_joint is not None:
        # the opened part's index among the published joints, -1 for every other part
        index = rec.open_joint if rec.publish_all else 0
        opened = obj.moved_by(rec.open_joint)[ref.draw.link]
        labels = np.where(opened, index, np.minimum(labels, -1)).astype(np.int8)
    messages = []
    for k, q in enumerate(queries):
        log = start + k * 10_000_000
        truth = observe(obj, q, placement, ObservationConfig(points=rec.points), rng)
        targets = moved_positions(obj, ref, q_ref, q, placement)
        messages += [
            (log, GT_POSES, _joint_state(t0, names, q[shown])),
            (log + 1, GT_CLOUDS, create_cloud(truth.points.astype(np.float32), header=_header(t0))),
            (
                log + 2,
                GT_TARGETS,
                create_cloud(targets.astype(np.float32), header=_header(t0), extra={"label": labels}),
            ),
        ]
    return messages


def _write_bag(out: str | Path, messages: list, description: dict, overwrite: bool) -> None:
    messages = sorted(messages, key=lambda m: m[0])
    with BagWriter(out, overwrite=overwrite) as bag:
        bag.add_topic(CLOUD_TOPIC, PointCloud2, "sensor")
        bag.add_topic(JOINT_TOPIC, JointState, "reliable")
        for topic in (GT_POSES, GT_CLOUDS, GT_TARGETS):
            bag.add_topic(topic, JointState if topic == GT_POSES else PointCloud2, "reliable")
        bag.add_topic(GT_DESCRIPTION, String, "latched")
        bag.write(GT_DESCRIPTION, messages[0][0] - 1, String(data=json.dumps(description)))
        for log, topic, msg in messages:
            bag.write(topic, log, msg)


def record_synthetic(out: str | Path, rec: Recording, overwrite: bool = False) -> dict:
    """Simulate the recording and write the bag; returns the ground-truth description."""
    obj, instance = find_object(rec.category, rec.seed, rec.joints)
    _check_recording(rec, obj)
    rng = np.random.default_rng([rec.seed, 7])
    joints = obj.movable_joints
    active = np.arange(len(joints)) if rec.open_joint is None else np.array([rec.open_joint])
    shown = np.arange(len(joints)) if rec.publish_all else active  # the joints the bag publishes
    names = [joints[k].name for k in shown]
    period = 1.0 / rec.rate_hz
    opening = Opening(obj.limits[:, 0], obj.limits[:, 1], active, (rec.frames - 1) * period)

    placement = random_placement(rng)
    ocfg = ObservationConfig(points=rec.points, partial=rec.partial, noise=rec.noise, outliers=rec.outliers)
    camera = None
    if rec.partial:
        camera = random_camera(rng, obj, opening.pose_at(OPEN_FROM), placement)
    frame_t = np.arange(rec.frames) * period
    sensor = _sensor_poses(rec, rng, np.zeros(3) if camera is None else camera)
    frames = []
    for t, pose in zip(frame_t, sensor):  # seen from the sensor where it is, in its own frame
        seen_from = None if camera is None else pose[:3, :3] @ camera + pose[:3, 3]
        obs = observe(obj, opening.pose_at_time(t), placement, ocfg, rng, seen_from)
        back = np.linalg.inv(pose)
        obs.points = obs.points @ back[:3, :3].T + back[:3, 3]
        frames.append(obs)

    t0 = int(rec.start_s * 1e9)
    queries = opening.pose_at(np.array(QUERY_FRACTIONS))
    ref, q_ref = frames[0], opening.pose_at_time(0.0)
    axis, point = obj.joint_frames(q_ref)
    description = {
        "category": rec.category,
        "instance": instance,
        "recording": asdict(rec),
        "sensor_frame": SENSOR_FRAME,
        "joint_names": names,
        "joint_types": ["prismatic" if joints[k].type == PRISMATIC else "revolute" for k in shown],
        "joint_limits": obj.limits[shown].tolist(),
        # axes and points on them at the reference pose, in the sensor frame
        "joint_axes": (axis[shown] @ placement[:3, :3].T).tolist(),
        "joint_points": (point[shown] @ placement[:3, :3].T + placement[:3, 3]).tolist(),
        "reference_stamp_ns": t0,
        "reference_pose": q_ref[shown].tolist(),
        "query_poses": queries[:, shown].tolist(),
        "frame_poses": [opening.pose_at_time(t)[shown].tolist() for t in frame_t],
        # each frame's sensor frame -> the first frame's (4x4); the truth is in the first frame's
        "sensor_poses": sensor.tolist(),
    }
    messages = _sensor_messages(rec, opening, frames, frame_t, shown, names, t0)
    end = max(m[0] for m in messages) + 100_000_000
    messages += _truth_messages(rec, obj, placement, ref, q_ref, queries, shown, names, t0, end, rng)
    _write_bag(out, messages, description, overwrite)
    return description
