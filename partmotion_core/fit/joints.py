"""What the articulation fit finds: the joint types, each moving joint's fitted motion, the
starts the fit takes, and the result of a pair (joints plus I1's part labels).

A part can ride on another moving part (a handle on a door leaf, a door on a drawer): its joint
has a parent, and its motion from φ1 is the parent's composed with its own about its axis as it
lay at φ1 (x -> T_parent(Δφ_parent) T_own(Δφ_own) x).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from partmotion_core.rigid import Motion, compose, rotation_about

REVOLUTE, PRISMATIC = "revolute", "prismatic"
MIN_PART_POINTS = 30  # a moving part with fewer points than this is not a part: the fit falls back
# a found type's margin below this is unsure: on the real one-joint pairs (kitchen and doors, whole
# and from one camera) the eight types found wrong won by -0.10 to 0.29 (all but one where both
# fits failed), every hinge whose fit held by 0.48 or more; slides won by -0.22 to 0.46 (a far-off
# hinge turns a drawer almost as it slides)
TYPE_SURE = 0.3
MOVED = 1e-9  # a joint whose position changed by more than this (rounding) moved between the frames


def moved_joints(pose1: np.ndarray, pose2: np.ndarray) -> np.ndarray:
    """Indices of the joints that moved between the two frames."""
    return np.flatnonzero(np.abs(np.asarray(pose2, float) - np.asarray(pose1, float)) > MOVED)


@dataclass
class JointMotion:
    """One joint's fitted motion, in the clouds' frame. pivot: a point on the axis (for a slide, a
    point of the part). rate: the motion per unit of φ that the two frames show with the
    magnitude left free (near 1.0 when the joint's units are radians or metres); scale: the rate
    the predictions use (1.0 when the units are known)."""

    joint: int
    type: str
    axis: np.ndarray
    pivot: np.ndarray
    scale: float = 1.0
    rate: float = 1.0
    residual: float = float("nan")  # robust loss per point of the fit, in units of the point spacing
    points: int = 0  # points of I1 on the part
    extent: float = 0.0  # the part's largest extent
    fallback: bool = False  # the fit failed and this is the initial guess
    # where the first frame's pose lies from the one told, as the frames show it (noisy readings,
    # units known): half the gap between the told and the seen motion, the noise split evenly
    shift: float = 0.0
    parent: int = -1  # the joint whose part carries this one (-1: the static body)
    # the type was not given: the margin it was found by (EstimatedJoint); NaN when it was given
    type_margin: float = float("nan")

    def transform(self, dphi: float) -> Motion:
        """(R, t) of the joint's own motion by dphi units (from the told first pose), about its axis
        as it lay at φ1: x -> R x + t. A child's motion in the clouds' frame is its parent's
        composed with this (Articulation.motions)."""
        amount = self.scale * (dphi - self.shift)
        if self.type == PRISMATIC:
            return Motion(np.eye(3), amount * self.axis)
        rot = rotation_about(self.axis, amount)
        return Motion(rot, self.pivot - rot @ self.pivot)


@dataclass
class InitialGuess:
    """Where a joint's fit starts: a unit axis (slide direction), a pivot and optionally the part's
    points of I1 (a boolean mask over the fit's points) and the rate."""

    joint: int
    type: str
    axis: np.ndarray
    pivot: np.ndarray
    mask: np.ndarray | None = None
    scale: float = 1.0


@dataclass
class Articulation:
    """The fitted joints and the part label of every point of I1: 0 static, j + 1 moved by the
    joint with index j in the pose vectors."""

    pose1: np.ndarray
    pose2: np.ndarray
    joints: list[JointMotion]
    labels: np.ndarray
    notes: list[str] = field(default_factory=list)
    # how badly the fitted parts explain the pair (robust cost per point, fit/articulation.py's
    # _pair_loss; NaN for a fallback): two fits of one pair compare by it
    loss: float = float("nan")

    def motions(self, pose3: np.ndarray) -> dict[int, Motion]:
        """Each fitted joint's part motion from φ1 to pose3 in the clouds' frame, parents' included."""
        by_joint = {jm.joint: jm for jm in self.joints}
        out: dict[int, Motion] = {}

        def motion(j: int) -> Motion:
            if j not in out:
                jm = by_joint[j]
                own = jm.transform(pose3[j] - self.pose1[j])
                out[j] = own if jm.parent not in by_joint else compose(motion(jm.parent), own)
            return out[j]

        for j in by_joint:
            motion(j)
        return out

    def predict(
        self, points1: np.ndarray, poses3: np.ndarray, labels: np.ndarray | None = None
    ) -> np.ndarray:
        """points1 (I1, or a cloud whose labels are given) moved to each row of poses3: (Q, N, 3)."""
        labels = self.labels if labels is None else labels
        poses3 = np.atleast_2d(np.asarray(poses3, dtype=float))
        out = np.repeat(points1[None].astype(float), len(poses3), axis=0)
        for q, p3 in enumerate(poses3):
            for j, (rot, t) in self.motions(p3).items():
                sel = labels == j + 1
                out[q, sel] = points1[sel] @ rot.T + t
        return out


@dataclass
class EstimatedJoint:
    """One moving joint as the Predictor API gives it (`p.articulation(state)`), in the clouds' frame.

    joint: its index in the pose vectors. type: "revolute" or "prismatic". axis: unit axis (for a
    slide, its direction), the motion positive about or along it as φ grows. pivot: a point on the
    axis (for a slide, a point of the part). rate: the motion per unit of φ that the two frames
    show with the magnitude left free (rad per rad, m per m: near 1.0 when the joint's units are
    what the method was told). residual: the fit's robust loss per point in point spacings (NaN
    where nothing was fitted: the model alone). points, extent: the moving part's size in I1
    (points; its largest extent). fallback: the fit failed and this is its start. labels: (N1,)
    part label of every point of I1, 0 static, j + 1 moved by joint j (one array, shared by the
    pair's joints). parent: the joint whose part carries this one (-1: the static body; the axis
    and pivot are as they lay at φ1). type_margin: where the type was not given, the margin it was
    found by: the log of the other type's fit's loss over this one's; below TYPE_SURE the type is
    unsure, below 0 the other explained it better but its fit failed or it was a hinge less than
    judge.HINGE_MARGIN better than a slide; NaN where given."""

    joint: int
    type: str
    axis: np.ndarray
    pivot: np.ndarray
    rate: float
    residual: float
    points: int
    extent: float
    fallback: bool
    labels: np.ndarray
    parent: int = -1
    type_margin: float = float("nan")

    @property
    def type_unsure(self) -> bool:
        return type_unsure(self.type_margin)


def type_unsure(margin: float) -> bool:
    """A type found (not given) by a margin below TYPE_SURE."""
    return bool(np.isfinite(margin) and margin < TYPE_SURE)


def estimated_joint(cloud1: np.ndarray, labels: np.ndarray, motion: JointMotion) -> EstimatedJoint:
    """A joint's motion as an EstimatedJoint, its part's size measured on cloud1's points labelled
    motion.joint + 1."""
    part = cloud1[labels == motion.joint + 1]
    extent = float((part.max(0) - part.min(0)).max()) if len(part) else 0.0
    return EstimatedJoint(
        int(motion.joint),
        motion.type,
        np.array(motion.axis, float),
        np.array(motion.pivot, float),
        float(motion.rate),
        float(motion.residual),
        len(part),
        extent,
        bool(motion.fallback),
        labels,
        int(motion.parent),
        float(motion.type_margin),
    )
