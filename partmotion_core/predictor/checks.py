"""A frame pair's inputs checked before any method runs: every refusal in one sentence of ours."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from partmotion_core.fit.joints import moved_joints

MIN_POINTS = 64
# A door opening or a drawer sliding out changes a cloud's extent by well under this factor; two
# frames further apart in size, or not overlapping, do not show one object from one sensor.
MAX_EXTENT_RATIO = 3.0
# No joint moves a point farther from the object's centre than this many times its size: an answer
# that does is garbage (a pose far outside the observed ones, a fit gone astray) and is refused.
MAX_REACH = 2.0
MAX_JOINT_POSITION = 100.0  # rad or m: a frame's joint position beyond ± this is no position (1e300 is not)


@dataclass(frozen=True)
class CheckedPair:
    """A frame pair as check_pair validated it: the clouds (N, 3), the joint positions (J,), and
    per joint whether it is prismatic (metres) and whether its type was given."""

    cloud1: np.ndarray
    pose1: np.ndarray
    cloud2: np.ndarray
    pose2: np.ndarray
    prismatic: np.ndarray
    typed: np.ndarray

    def with_cloud2(self, cloud2: np.ndarray) -> CheckedPair:
        """The pair with cloud2 replaced (brought into cloud1's frame)."""
        return replace(self, cloud2=cloud2)

    def joints(self, keep: np.ndarray) -> CheckedPair:
        """The pair told only the joints `keep` (indices)."""
        return replace(
            self,
            pose1=self.pose1[keep],
            pose2=self.pose2[keep],
            prismatic=self.prismatic[keep],
            typed=self.typed[keep],
        )


def check_cloud(x, name: str, min_points: int = MIN_POINTS) -> np.ndarray:
    """x as an (N, 3) float array of finite points, at least min_points of them."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array of points, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    if len(a) < min_points:
        raise ValueError(f"{name} has {len(a)} points; at least {min_points} are needed")
    return a


def _pose(x, name: str) -> np.ndarray:
    a = np.atleast_1d(np.asarray(x, dtype=np.float64))
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{name} must be a number or a 1-D vector of joint positions, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} is not finite")
    if np.abs(a).max() > MAX_JOINT_POSITION:
        raise ValueError(
            f"{name} {a.tolist()} lies beyond ±{MAX_JOINT_POSITION:g}, no joint position in radians or metres"
        )
    return a


def check_poses(n_joints: int, poses) -> np.ndarray:
    """Target poses as a (Q, J) array; ValueError when they do not fit the pair's joints."""
    q = np.asarray(poses, dtype=np.float64)
    if q.ndim == 0:
        q = q.reshape(1, 1)
    elif q.ndim == 1:
        q = q.reshape(-1, 1) if n_joints == 1 else q.reshape(1, -1)
    if q.ndim != 2 or q.shape[1] != n_joints or q.shape[0] == 0:
        raise ValueError(
            f"poses must be (Q, {n_joints}) for this pair's {n_joints} joint(s), got shape {np.shape(poses)}"
        )
    if not np.isfinite(q).all():
        raise ValueError("poses contain NaN or infinite values")
    return q


def check_pair(
    cloud1,
    pose1,
    cloud2,
    pose2,
    prismatic,
    max_joints: int,
    taker: str = "the fit",
    moving: bool = True,
    overlap: bool = True,
) -> CheckedPair:
    """The pair validated (CheckedPair); ValueError with one
    sentence. prismatic: per joint True (metres), False (radians) or None (type not given; typed
    is False there and prismatic False). max_joints: the most joints `taker` takes, of those that
    moved (moving: a joint held still costs the fits nothing) or of all in the pose vector.
    overlap: the clouds must overlap in space (one sensor frame; a camera that may have moved is
    checked once registered, check_overlap)."""
    c1, c2 = check_cloud(cloud1, "cloud1"), check_cloud(cloud2, "cloud2")
    p1, p2 = _pose(pose1, "pose1"), _pose(pose2, "pose2")
    if p1.shape != p2.shape:
        raise ValueError(f"pose1 has {p1.size} joints but pose2 has {p2.size}")
    moved = moved_joints(p1, p2)
    n = moved.size if moving else p1.size
    if n > max_joints:
        kind = "joints moving at once" if moving else "joints"
        raise ValueError(f"{taker} takes at most {max_joints} {kind}, got {n}")
    if not moved.size:
        raise ValueError("pose1 equals pose2: the two frames must be taken at different part poses")
    given = [False] * p1.size if prismatic is None else list(np.asarray(prismatic, object).reshape(-1))
    if len(given) != p1.size:
        raise ValueError(f"prismatic has {len(given)} entries for {p1.size} joints")
    if any(
        t is not None and not (isinstance(t, (bool, int, np.bool_, np.integer)) and t in (0, 1))
        for t in given
    ):
        raise ValueError("prismatic entries must be True (metres), False (radians) or None (not given)")
    typed = np.array([t is not None for t in given], bool)
    prism = np.array([bool(t) for t in given], bool)
    (lo1, hi1), (lo2, hi2) = (c1.min(0), c1.max(0)), (c2.min(0), c2.max(0))
    e1, e2 = float((hi1 - lo1).max()), float((hi2 - lo2).max())
    if max(e1, e2) > MAX_EXTENT_RATIO * max(min(e1, e2), 1e-9):
        raise ValueError(
            f"the clouds' extents ({e1:.3g} m and {e2:.3g} m) differ by more than {MAX_EXTENT_RATIO:g} "
            "times: the two frames do not show one object"
        )
    if overlap:
        check_overlap(c1, c2)
    return CheckedPair(c1, p1, c2, p2, prism, typed)


def check_overlap(c1: np.ndarray, c2: np.ndarray) -> None:
    """ValueError unless the two clouds' bounding boxes overlap (in the first cloud's frame)."""
    if (np.maximum(c1.min(0), c2.min(0)) > np.minimum(c1.max(0), c2.max(0))).any():
        raise ValueError(
            "the two clouds do not overlap in space: the frames do not show one object from one sensor frame"
        )


def check_viewpoint(viewpoint, name: str) -> np.ndarray | None:
    """A frame's sensor position in its cloud's frame as a 3-vector, or None (unknown)."""
    if viewpoint is None:
        return None
    v = np.asarray(viewpoint, float).reshape(-1)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"{name} must be the sensor's position (3 finite numbers) or None (unknown)")
    return v


def check_reach(clouds: np.ndarray, cloud1: np.ndarray) -> np.ndarray:
    """clouds (Q, N, 3) if finite and within MAX_REACH sizes of cloud1's centre; ValueError otherwise."""
    if not np.isfinite(clouds).all():
        raise ValueError("the prediction is not finite; refused")
    lo, hi = cloud1.min(0), cloud1.max(0)
    size = max(float(np.linalg.norm(hi - lo)), 1e-9)
    far = float(np.linalg.norm(clouds - (lo + hi) / 2, axis=-1).max())
    if far > MAX_REACH * size:
        raise ValueError(
            f"the prediction puts points {far:.3g} m from the observed object, more than {MAX_REACH:g} times "
            f"its size ({size:.3g} m): the pose lies too far outside the observed ones; refused"
        )
    return clouds
