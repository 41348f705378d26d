"""Clutter around an object as a robot's crop box leaves it: the floor under it, the wall behind
it, a box beside it (all static) and a gripper holding the moving part (it moves with the part).

Clutter is added as extra links of a copy of the object, fixed to the root or to the moving part,
so sampling, ray casting, labels and motions treat it like any surface. The wall stands behind
the object's front (ArticulatedObject.front, where a robot looks from).
"""

from __future__ import annotations

import numpy as np
import trimesh

from partmotion_core.data.articulated import FIXED, ArticulatedObject, Joint, Link, swept_bounds
from partmotion_core.data.procedural import box, merge

CLUTTER_KINDS = ("floor", "wall", "box", "gripper")
CLUTTER_SHARE = 1 / 3  # of a cloud's points: half as many clutter points again as the object's
WALL_GAP = 0.03  # of the object's extent (3 cm behind a 1 m cabinet)


def _quad(corner: np.ndarray, u: np.ndarray, v: np.ndarray) -> trimesh.Trimesh:
    """A one-sided rectangle spanned by u and v from a corner; its normal is u × v."""
    vertices = np.array([corner, corner + u, corner + u + v, corner + v])
    return trimesh.Trimesh(vertices, [[0, 1, 2], [0, 2, 3]], process=False)


def _handle_point(obj: ArticulatedObject, joint_index: int) -> tuple[str, np.ndarray, np.ndarray]:
    """(link, point, outward normal) in that link's frame where a gripper would hold the part: the
    part's surface point farthest from a hinge's axis, or farthest out along a slide."""
    joint = obj.movable_joints[joint_index]
    inside = obj.moved_by(joint_index)
    names = [n for n, m in zip(obj.link_names, inside) if m and obj.links[n].mesh is not None]
    if not names:
        raise ValueError(f"object '{obj.name}': joint '{joint.name}' moves no geometry")
    name = joint.child if joint.child in names else names[0]
    mesh = obj.links[name].mesh
    poses = dict(zip(obj.link_names, obj.link_poses(obj.limits[:, 0])))
    to_link = np.linalg.inv(poses[name]) @ poses[joint.parent] @ joint.origin  # joint frame -> link
    axis, origin = to_link[:3, :3] @ joint.axis, to_link[:3, 3]
    v = np.asarray(mesh.vertices)
    if joint.is_prismatic:
        score = v @ axis
    else:
        rel = v - origin
        score = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
    point, _, face = trimesh.proximity.closest_point(mesh, v[[int(np.argmax(score))]])
    return name, point[0], np.asarray(mesh.face_normals)[face[0]]


def _gripper(point: np.ndarray, normal: np.ndarray, size: float) -> trimesh.Trimesh:
    """A palm and two fingers standing off the surface along its normal, about `size` long."""
    n = normal / np.linalg.norm(normal)
    a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    frame = np.eye(4)
    frame[:3, :3] = np.stack([a, b, n], axis=1)
    frame[:3, 3] = point
    mesh = merge(
        box([0.6 * size, 0.3 * size, 0.3 * size], [0, 0, 0.75 * size]),  # palm
        box([0.1 * size, 0.25 * size, 0.6 * size], [0.25 * size, 0, 0.3 * size]),
        box([0.1 * size, 0.25 * size, 0.6 * size], [-0.25 * size, 0, 0.3 * size]),
    )
    mesh.apply_transform(frame)
    return mesh


def with_clutter(
    obj: ArticulatedObject, kinds: tuple[str, ...], moving: np.ndarray, rng: np.random.Generator
) -> tuple[ArticulatedObject, np.ndarray]:
    """A copy of obj with the clutter `kinds` as extra links, and a mask over its links marking
    clutter. The gripper holds the part of the first joint in `moving` (indices of movable joints)."""
    unknown = sorted(set(kinds) - set(CLUTTER_KINDS))
    if unknown:
        raise ValueError(f"unknown clutter {unknown}; choose from {', '.join(CLUTTER_KINDS)}")
    _, swept = swept_bounds(obj)
    extent = float((swept[1] - swept[0]).max())
    axis, sign = obj.front
    side = 1 - axis  # the other horizontal axis: beside the object
    margin = 0.3 * extent
    lo, hi = swept[0] - margin, swept[1] + margin
    floor_z = swept[0, 2] - 1e-3 * extent
    added: list[tuple[str, trimesh.Trimesh, str]] = []
    if "floor" in kinds:
        u, v = np.zeros(3), np.zeros(3)
        u[0], v[1] = hi[0] - lo[0], hi[1] - lo[1]
        added.append(("clutter_floor", _quad(np.array([lo[0], lo[1], floor_z]), u, v), obj.root))
    if "wall" in kinds:  # behind: the side opposite the front, facing the object
        at = swept[0, axis] - WALL_GAP * extent if sign > 0 else swept[1, axis] + WALL_GAP * extent
        corner = np.array([lo[0], lo[1], floor_z])
        corner[axis] = at
        u, v = np.zeros(3), np.zeros(3)
        u[side], v[2] = hi[side] - lo[side], swept[1, 2] + 0.2 * extent - floor_z
        if np.cross(u, v)[axis] * sign < 0:  # face the object
            corner, u = corner + u, -u
        added.append(("clutter_wall", _quad(corner, u, v), obj.root))
    if "box" in kinds:
        edge = rng.uniform(0.25, 0.4) * extent
        center = (swept[0] + swept[1]) / 2
        beside = 1.0 if rng.random() < 0.5 else -1.0
        center[side] = (swept[1, side] if beside > 0 else swept[0, side]) + beside * (
            0.05 * extent + edge / 2
        )
        center[2] = floor_z + edge / 2
        added.append(("clutter_box", box([edge] * 3, center), obj.root))
    if "gripper" in kinds:
        link, point, normal = _handle_point(obj, int(moving[0]))
        added.append(("clutter_gripper", _gripper(point, normal, 0.1 * extent), link))
    links = [Link(n, obj.links[n].mesh) for n in obj.link_names] + [Link(n, m) for n, m, _ in added]
    joints = list(obj.joints) + [Joint(f"{n}_fixed", FIXED, parent, n) for n, _, parent in added]
    scene = ArticulatedObject(obj.name, links, joints, obj.category, obj.front)
    return scene, np.arange(len(scene.link_names)) >= len(obj.link_names)  # the added links come last
