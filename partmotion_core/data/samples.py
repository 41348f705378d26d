"""Training/test samples ((I1, φ1), (I2, φ2), φ3, I3) in a canonical frame.

I1, I2 and I3 are independent surface draws (no point correspondences). The canonical frame
centres the bounding box of I1 ∪ I2 and divides by its largest extent; prismatic positions are
divided by the same factor, revolute ones stay in radians. `center` and `scale` map back:
sensor = canonical * scale + center. With pose_units "fraction", φ is (q - lo) / (hi - lo) of each
joint's range instead, and `joint_rate` is the joint motion one unit of φ makes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from partmotion_core.data.articulated import PRISMATIC, ArticulatedObject
from partmotion_core.data.clutter import with_clutter
from partmotion_core.data.observe import (
    OUTLIER,
    ObservationConfig,
    moved_positions,
    observe,
    point_labels,
    random_camera,
    random_placement,
)
from partmotion_core.rigid import canonical_frame, rotation_about

POSE_MODES = ("any", "interpolate", "extrapolate")
POSE_UNITS = ("joint", "fraction")


@dataclass
class Sample:
    points1: np.ndarray  # (N, 3) canonical frame
    points2: np.ndarray
    points3: np.ndarray
    pose1: np.ndarray  # (J,) joint units (prismatic scaled like the points), or fractions of the range
    pose2: np.ndarray
    pose3: np.ndarray
    target1: np.ndarray  # (N, 3) where each point of I1 is at φ3 (for the end-point error)
    labels1: np.ndarray  # (N,) movable joint moving the point, -1 static, -2 outlier (evaluation only)
    labels2: np.ndarray
    labels3: np.ndarray
    clutter1: np.ndarray  # (N,) bool: the point of I1 lies on clutter (floor, wall, box, gripper)
    joint_type: np.ndarray  # (J,) 0 revolute/continuous, 1 prismatic
    joint_axis: np.ndarray  # (J, 3) unit axis, canonical frame, at φ1
    joint_point: np.ndarray  # (J, 3) a point on the axis at φ1 (prismatic: the joint origin)
    joint_limits: np.ndarray  # (J, 2) in φ's units
    # (J,) joint motion (rad, canonical length) per unit of φ: 1, or the range for fractions
    joint_rate: np.ndarray
    center: np.ndarray  # (3,) sensor-frame position of the canonical origin
    scale: float  # sensor metres per canonical unit
    placement: np.ndarray  # (4, 4) object -> sensor
    up: np.ndarray  # (3,) gravity-up direction in the canonical frame
    # (3,) the sensor of each frame in its own frame, canonical units (single views); NaN for whole clouds
    viewpoint1: np.ndarray
    viewpoint2: np.ndarray
    # (4, 4) frame 2 -> frame 1, canonical units: how the sensor moved between the frames
    # (identity for a still one); points2 and viewpoint2 are in frame 2, everything else in frame 1
    camera_motion: np.ndarray
    category: str
    object_id: str

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class SampleConfig:
    observation: ObservationConfig = ObservationConfig()
    pose_mode: str = "any"  # where φ3 lies relative to φ1, φ2
    min_delta: float = 0.15  # least |φ2 - φ1| as a fraction of each joint's range
    move: str = "all"  # "all": every movable joint is φ; "one": one random joint moves, the rest hold still
    # "joint": φ in radians / canonical lengths; "fraction": φ as a fraction of each joint's range
    # (0..1), as a robot that only knows "how far open" reports it
    pose_units: str = "joint"
    # (metres, degrees): the sensor moves by up to this far and turns by half to all of this angle
    # between the first and the second frame (a head turning, a base backing up); 0, 0: still
    camera_motion: tuple[float, float] = (0.0, 0.0)

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> SampleConfig:
        observation = dict(d["observation"])
        observation["clutter"] = tuple(observation.get("clutter", ()))
        return SampleConfig(
            ObservationConfig(**observation),
            d["pose_mode"],
            d["min_delta"],
            d.get("move", "all"),
            d.get("pose_units", "joint"),
            tuple(d.get("camera_motion", (0.0, 0.0))),
        )


def sample_poses(limits: np.ndarray, mode: str, min_delta: float, rng: np.random.Generator):
    """φ1, φ2, φ3 per joint within its limits; |φ2 - φ1| ≥ min_delta of the range."""
    if mode not in POSE_MODES:
        raise ValueError(f"pose mode must be one of {POSE_MODES}, got '{mode}'")
    lo, hi = limits[:, 0], limits[:, 1]
    span = hi - lo
    if mode == "extrapolate":
        # φ1, φ2 bound an interval that leaves room on at least one side for φ3.
        width = rng.uniform(min_delta, 0.6, size=len(lo)) * span
        start = lo + rng.uniform(0, 1, size=len(lo)) * (span - width)
        a, b = start, start + width
        room_low, room_high = a - lo, hi - b
        go_high = rng.random(len(lo)) * (room_low + room_high) < room_high
        p3 = np.where(go_high, b + rng.random(len(lo)) * room_high, lo + rng.random(len(lo)) * room_low)
        swap = rng.random(len(lo)) < 0.5
        return np.where(swap, b, a), np.where(swap, a, b), p3
    gap = rng.uniform(min_delta, 1.0, size=len(lo)) * span
    p1 = lo + rng.random(len(lo)) * (span - gap)
    p2 = p1 + gap
    swap = rng.random(len(lo)) < 0.5
    p1, p2 = np.where(swap, p2, p1), np.where(swap, p1, p2)
    if mode == "interpolate":
        p3 = p1 + rng.random(len(lo)) * (p2 - p1)
    else:
        p3 = lo + rng.random(len(lo)) * span
    return p1, p2, p3


def _joint_poses(obj: ArticulatedObject, cfg: SampleConfig, rng: np.random.Generator, poses):
    """(the joints that move, their three poses p1..p3, every joint's three poses q1..q3)."""
    limits = obj.limits
    active = np.arange(len(limits))
    if cfg.move == "one" and poses is None:
        active = np.array([rng.integers(len(limits))])
    p = poses if poses is not None else sample_poses(limits[active], cfg.pose_mode, cfg.min_delta, rng)
    if len(active) == len(limits):
        return active, p, p
    rest = limits[:, 0] + rng.random(len(limits)) * (limits[:, 1] - limits[:, 0])
    q = []
    for pose in p:
        full = rest.copy()
        full[active] = pose
        q.append(full)
    return active, p, q


def _cameras(obj, ocfg: ObservationConfig, placement, q1, rng) -> list:
    """The three frames' cameras: None for whole-object clouds, one camera for all three with
    fixed_camera, else one each, all looking at the object's centre at q1."""
    if not ocfg.partial:
        return [None] * 3
    cams = [random_camera(rng, obj, q1, placement) for _ in range(1 if ocfg.fixed_camera else 3)]
    return cams * 3 if ocfg.fixed_camera else cams


def sensor_motion(axis: np.ndarray, degrees: float, shift: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """(4, 4) a sensor turned by `degrees` about the unit axis through `pivot`, then moved by
    `shift`: its new frame -> its old one."""
    out = np.eye(4)
    rot = rotation_about(axis, np.deg2rad(degrees))
    out[:3, :3], out[:3, 3] = rot, pivot - rot @ pivot + shift
    return out


def random_camera_motion(
    rng: np.random.Generator, bound: tuple[float, float], pivot: np.ndarray
) -> np.ndarray:
    """frame 2 -> frame 1 (4, 4): the sensor turned about `pivot` (the camera, or the sensor
    origin for whole clouds) by half to all of bound's degrees about a random axis and moved by
    up to its metres in a random direction; the identity where bound is (0, 0)."""
    metres, most_degrees = bound
    if metres <= 0 and most_degrees <= 0:
        return np.eye(4)
    axis, direction = rng.normal(size=3), rng.normal(size=3)
    degrees = most_degrees * rng.uniform(0.5, 1.0)
    shift = direction / np.linalg.norm(direction) * metres * rng.uniform(0, 1)
    return sensor_motion(axis / np.linalg.norm(axis), degrees, shift, pivot)


def _labels(obj: ArticulatedObject, active: np.ndarray, o) -> np.ndarray:
    """Per point: the index among the active joints of the one that moves it, -1 static."""
    if len(active) == len(obj.limits):
        return point_labels(obj, o)
    lab = np.where(obj.moved_by(int(active[0]))[o.draw.link], 0, -1).astype(np.int8)
    lab[o.outlier] = OUTLIER
    return lab


def _observations(
    obj: ArticulatedObject,
    cfg: SampleConfig,
    rng: np.random.Generator,
    placement: np.ndarray,
    active: np.ndarray,
    qs: tuple[np.ndarray, np.ndarray, np.ndarray],
):
    """The scene (the object, with its clutter), its three observations, each frame's camera
    (None: a whole cloud) and the second sensor's motion (4, 4, world)."""
    cams = _cameras(obj, cfg.observation, placement, qs[0], rng)
    # the second frame's sensor moved: it sees from camera_motion applied to its camera, and its
    # points are expressed in its own frame (the truth stays in the first frame)
    moved = random_camera_motion(rng, cfg.camera_motion, np.zeros(3) if cams[0] is None else cams[0])
    if cams[1] is not None:
        cams[1] = moved[:3, :3] @ cams[1] + moved[:3, 3]
    scene, clutter = obj, None
    if cfg.observation.clutter:  # one scene for the three frames: the clutter stays put
        scene, clutter = with_clutter(obj, cfg.observation.clutter, active, rng)
    obs = [observe(scene, q, placement, cfg.observation, rng, cam, clutter) for q, cam in zip(qs, cams)]
    return scene, obs, cams, moved


def _phi_units(pose_units: str, limits: np.ndarray, unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(offset, joint units per unit of φ) per joint: φ in joint units (scaled like the points), or
    as a fraction of each joint's range."""
    if pose_units == "fraction":
        return limits[:, 0], limits[:, 1] - limits[:, 0]
    return np.zeros(len(limits)), unit


def _viewpoint(cam: np.ndarray | None, frame: np.ndarray, canon) -> np.ndarray:
    """A frame's camera in canonical units of that frame (4, 4 from the first), NaN for a whole cloud."""
    return np.full(3, np.nan, np.float32) if cam is None else canon(frame[:3, :3] @ cam + frame[:3, 3])


def _canonical_motion(moved: np.ndarray, center: np.ndarray, scale: float) -> np.ndarray:
    """A rigid motion (4, 4, world units) as the same motion in canonical units."""
    out = moved.copy()
    out[:3, 3] = (moved[:3, :3] @ center + moved[:3, 3] - center) / scale
    return out.astype(np.float32)


def make_sample(
    obj: ArticulatedObject,
    cfg: SampleConfig,
    rng: np.random.Generator,
    poses: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> Sample:
    """One sample of `obj` at a random placement (poses drawn unless given, joint units). With
    cfg.move == "one" (objects with many joints, e.g. real cabinets), one random joint k moves
    between the frames, the others keep one random position; φ is then the 1-vector of joint k and
    labels mark the points joint k moves (its whole subtree)."""
    if cfg.move not in ("all", "one"):
        raise ValueError(f"move must be 'all' or 'one', got '{cfg.move}'")
    if cfg.pose_units not in POSE_UNITS:
        raise ValueError(f"pose_units must be one of {POSE_UNITS}, got '{cfg.pose_units}'")
    limits = obj.limits
    active, (p1, p2, p3), (q1, q2, q3) = _joint_poses(obj, cfg, rng, poses)
    placement = random_placement(rng, cfg.observation.max_tilt_deg)
    scene, obs, cams, moved = _observations(obj, cfg, rng, placement, active, (q1, q2, q3))
    target = moved_positions(scene, obs[0], q1, q3, placement)

    center, scale = canonical_frame(obs[0].points, obs[1].points)  # of the scene: one frame
    back = np.linalg.inv(moved)  # frame 1 -> frame 2
    points2 = obs[1].points @ back[:3, :3].T + back[:3, 3]
    prismatic = np.array([obj.movable_joints[k].type == PRISMATIC for k in active])
    unit = np.where(prismatic, scale, 1.0)  # joint units per canonical unit
    offset, per_phi = _phi_units(cfg.pose_units, limits[active], unit)

    axis, point = obj.joint_frames(q1)
    axis, point = axis[active] @ placement[:3, :3].T, point[active] @ placement[:3, :3].T + placement[:3, 3]

    def canon(x):
        return ((x - center) / scale).astype(np.float32)

    return Sample(
        points1=canon(obs[0].points),
        points2=canon(points2),
        points3=canon(obs[2].points),
        pose1=((p1 - offset) / per_phi).astype(np.float32),
        pose2=((p2 - offset) / per_phi).astype(np.float32),
        pose3=((p3 - offset) / per_phi).astype(np.float32),
        target1=canon(target),
        labels1=_labels(scene, active, obs[0]),
        labels2=_labels(scene, active, obs[1]),
        labels3=_labels(scene, active, obs[2]),
        clutter1=obs[0].clutter,
        joint_type=prismatic.astype(np.int8),
        joint_axis=axis.astype(np.float32),
        joint_point=canon(point),
        joint_limits=((limits[active] - offset[:, None]) / per_phi[:, None]).astype(np.float32),
        joint_rate=(per_phi / unit).astype(np.float32),
        center=center,
        scale=scale,
        placement=placement,
        up=np.array([0.0, 0.0, 1.0], np.float32),  # canonical frame is not rotated: sensor +z
        viewpoint1=_viewpoint(cams[0], np.eye(4), canon),
        viewpoint2=_viewpoint(cams[1], back, canon),  # in the second frame's own
        camera_motion=_canonical_motion(moved, center, scale),
        category=obj.category,
        object_id=obj.name,
    )
