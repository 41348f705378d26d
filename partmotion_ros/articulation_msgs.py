"""The joints of a frame pair as ROS messages: ArticulatedJoint entries, the labelled first cloud
and RViz markers (an arrow along each axis, the sweep of the part's far corner, the joint's name)."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Quaternion, Transform, Vector3
from scipy.spatial.transform import Rotation
from visualization_msgs.msg import Marker, MarkerArray

from partmotion.msg import ArticulatedJoint
from partmotion_core.fit.joints import PRISMATIC, EstimatedJoint
from partmotion_core.fit.registration import CameraMotion
from partmotion_ros.pointcloud2 import create_cloud

NAMESPACE = "partmotion"
SWEEP_STEPS = 24  # poses along each joint's range in the sweep line
COLOURS = ((0.95, 0.35, 0.1), (0.1, 0.55, 0.95), (0.2, 0.75, 0.3), (0.8, 0.3, 0.8))  # per joint, cycled


def joint_msgs(joints: list[EstimatedJoint], names: list[str]) -> list[ArticulatedJoint]:
    """One ArticulatedJoint per joint; names[j] names the joint with index j."""
    return [
        ArticulatedJoint(
            name=names[jm.joint],
            type=jm.type,
            axis=Vector3(x=float(jm.axis[0]), y=float(jm.axis[1]), z=float(jm.axis[2])),
            pivot=Point(x=float(jm.pivot[0]), y=float(jm.pivot[1]), z=float(jm.pivot[2])),
            rate=float(jm.rate),
            residual=float(jm.residual),
            part_points=int(jm.points),
            part_extent=float(jm.extent),
            fallback=bool(jm.fallback),
            parent=int(jm.parent),
            type_found=bool(np.isfinite(jm.type_margin)),
            type_margin=float(jm.type_margin),
        )
        for jm in joints
    ]


def camera_msg(camera: CameraMotion) -> tuple[str, Transform]:
    """The camera motion's source and its transform (second frame -> first) as ROS holds them."""
    x, y, z, w = Rotation.from_matrix(camera.rotation).as_quat()
    t = camera.translation
    return camera.source, Transform(
        translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
        rotation=Quaternion(x=float(x), y=float(y), z=float(z), w=float(w)),
    )


def segmentation_cloud(cloud1: np.ndarray, labels: np.ndarray, frame_id: str, stamp: Time):
    """The first cloud with a uint32 `label` field (0 static, j + 1 moved by joint j)."""
    return create_cloud(cloud1.astype(np.float32), frame_id, stamp, extra={"label": labels.astype(np.uint32)})


def far_corner(
    cloud1: np.ndarray, part: np.ndarray, type: str, axis: np.ndarray, pivot: np.ndarray
) -> int | None:
    """Index of the point of the part (a mask over cloud1) whose sweep shows the motion best: for
    a hinge the middle of the edge farthest from the axis (the farthest point, less its offset
    along the axis from the part's middle, so that one of a long edge's many equally far points
    is chosen the same way every time); for a slide the foremost point. None: no part."""
    idx = np.flatnonzero(part)
    if not len(idx):
        return None
    d = cloud1[idx] - pivot
    along = d @ axis
    if type == PRISMATIC:
        return int(idx[np.argmax(along)])
    radial = np.linalg.norm(d - np.outer(along, axis), axis=1)
    return int(idx[np.argmax(radial - np.abs(along - np.median(along)))])


def _point(x: np.ndarray) -> Point:
    return Point(x=float(x[0]), y=float(x[1]), z=float(x[2]))


def articulation_markers(
    joints: list[EstimatedJoint],
    names: list[str],
    cloud1: np.ndarray,
    sweeps: dict[int, np.ndarray],
    frame_id: str,
    stamp: Time,
) -> MarkerArray:
    """A DELETEALL (the previous pair's markers go), then per joint: an arrow along its axis
    through its pivot (a part's length, from its centre for a slide), the line of `sweeps[j]`
    (the far corner's predicted positions across the range) and a text with its name and type."""
    out = [Marker(action=Marker.DELETEALL, ns=NAMESPACE)]
    out[0].header.frame_id, out[0].header.stamp = frame_id, stamp
    for jm in joints:
        r, g, b = COLOURS[jm.joint % len(COLOURS)]
        length = jm.extent if jm.extent > 0 else float(np.ptp(cloud1, axis=0).max()) / 2
        part = cloud1[jm.labels == jm.joint + 1]
        if jm.type == PRISMATIC:
            start = part.mean(0) if len(part) else jm.pivot
            ends = (start, start + length * jm.axis)
        else:
            ends = (jm.pivot - 0.5 * length * jm.axis, jm.pivot + 0.5 * length * jm.axis)
        markers = [
            Marker(type=Marker.ARROW, points=[_point(e) for e in ends]),
            Marker(
                type=Marker.TEXT_VIEW_FACING,
                text=f"{names[jm.joint]} ({jm.type})" + (" fell back" if jm.fallback else ""),
            ),
        ]
        markers[0].scale.x, markers[0].scale.y, markers[0].scale.z = (
            0.02 * length,
            0.05 * length,
            0.1 * length,
        )
        markers[1].pose.position = _point(ends[1] + 0.05 * length * jm.axis)
        markers[1].scale.z = 0.08 * length
        if jm.joint in sweeps:
            line = Marker(type=Marker.LINE_STRIP, points=[_point(x) for x in sweeps[jm.joint]])
            line.scale.x = 0.01 * length
            markers.append(line)
        for k, m in enumerate(markers):
            m.header.frame_id, m.header.stamp, m.ns, m.id, m.action = (
                frame_id,
                stamp,
                NAMESPACE,
                3 * jm.joint + k,
                Marker.ADD,
            )
            m.color.r, m.color.g, m.color.b, m.color.a = r, g, b, 1.0
            m.pose.orientation.w = 1.0
        out += markers
    return MarkerArray(markers=out)
