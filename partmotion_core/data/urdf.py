"""URDF import (PartNet-Mobility or a robot's own objects) into an ArticulatedObject.

yourdfpy parses the XML; meshes are loaded here with trimesh so that a missing or empty mesh
file is skipped with a warning instead of failing the whole object.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import trimesh
import yourdfpy

from partmotion_core.data.articulated import (
    CONTINUOUS,
    FIXED,
    MOVABLE,
    ArticulatedObject,
    Joint,
    Link,
    front_side,
)

log = logging.getLogger(__name__)


def _resolve(filename: str, base: Path) -> Path:
    if filename.startswith("package://"):
        filename = filename.split("/", 3)[-1]  # package://<pkg>/<path> relative to the URDF's folder
    elif filename.startswith("file://"):
        filename = filename[len("file://") :]
    path = Path(filename)
    return path if path.is_absolute() else base / path


def _load_mesh(path: Path, scale) -> trimesh.Trimesh | None:
    if not path.is_file():
        log.warning("mesh %s is missing; skipped", path)
        return None
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for unreadable files
        log.warning("mesh %s could not be read (%s); skipped", path, e)
        return None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        log.warning("mesh %s is empty; skipped", path)
        return None
    if scale is not None:
        mesh.apply_scale(np.broadcast_to(np.asarray(scale, dtype=float), (3,)))
    return trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=False)


def _link_mesh(link, base: Path, use_collision: bool) -> trimesh.Trimesh | None:
    parts = []
    for element in link.collisions if use_collision else link.visuals:
        geometry = element.geometry
        mesh = None
        if geometry.mesh is not None:
            mesh = _load_mesh(_resolve(geometry.mesh.filename, base), geometry.mesh.scale)
        elif geometry.box is not None:
            mesh = trimesh.creation.box(extents=geometry.box.size)
        elif geometry.cylinder is not None:
            mesh = trimesh.creation.cylinder(radius=geometry.cylinder.radius, height=geometry.cylinder.length)
        elif geometry.sphere is not None:
            mesh = trimesh.creation.icosphere(radius=geometry.sphere.radius)
        if mesh is not None:
            if element.origin is not None:
                mesh.apply_transform(element.origin)
            parts.append(mesh)
    return trimesh.util.concatenate(parts) if parts else None


def category_of(urdf_path: Path) -> str:
    """PartNet-Mobility's meta.json category if present, else the folder name without its id."""
    meta = urdf_path.parent / "meta.json"
    if meta.is_file():
        try:
            return str(json.loads(meta.read_text())["model_cat"]).lower()
        except (ValueError, KeyError):
            pass
    return urdf_path.parent.name.rsplit("_", 1)[0].lower()


def _joint_range(
    j,
    path: Path,
    s: float,
    continuous_range: tuple[float, float],
    unlimited_revolute_range: tuple[float, float],
) -> tuple[str, float, float]:
    """A URDF joint's type and limits as imported (load_urdf: what moves, in what range, scaled)."""
    jtype = j.type
    lower = upper = 0.0
    if jtype == CONTINUOUS:
        lower, upper = continuous_range
    elif jtype in MOVABLE:
        if j.limit is None or j.limit.lower is None or j.limit.upper is None:
            if jtype == "revolute":
                lower, upper = unlimited_revolute_range
                log.warning(
                    "revolute joint %s in %s has no limits; using [%g, %g]", j.name, path, lower, upper
                )
            else:
                log.warning("prismatic joint %s in %s has no limits; imported as fixed", j.name, path)
                jtype = FIXED
        else:
            lower, upper = sorted((float(j.limit.lower), float(j.limit.upper)))
            if upper - lower < 1e-6:
                log.warning(
                    "joint %s in %s has degenerate limits [%g, %g]; imported as fixed",
                    j.name,
                    path,
                    lower,
                    upper,
                )
                jtype, lower, upper = FIXED, 0.0, 0.0
            elif jtype == "prismatic":
                lower, upper = lower * s, upper * s
    elif jtype != FIXED:
        log.warning(
            "joint %s in %s has type %s, which we do not model; imported as fixed", j.name, path, jtype
        )
        jtype = FIXED
    return jtype, lower, upper


def load_urdf(
    path: str | Path,
    scale: float = 1.0,
    use_collision: bool = False,
    continuous_range: tuple[float, float] = (-np.pi, np.pi),
    unlimited_revolute_range: tuple[float, float] = (0.0, np.pi / 2),
) -> ArticulatedObject:
    """An ArticulatedObject from a URDF file.

    `scale` multiplies all lengths (meshes, joint origins, prismatic limits). Continuous joints
    get `continuous_range`, revolute joints without a <limit> (hinges restored from PartNet's
    semantics) get `unlimited_revolute_range`, prismatic ones without limits become fixed;
    joints with degenerate limits (lower == upper) cannot move and are imported as fixed, with a
    warning.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"URDF {path} does not exist")
    try:
        urdf = yourdfpy.URDF.load(
            str(path),
            build_scene_graph=False,
            load_meshes=False,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
        )
    except Exception as e:  # malformed XML, unknown elements
        raise ValueError(f"URDF {path} could not be parsed: {e}") from None
    robot = urdf.robot
    s = float(scale)
    links = []
    for link in robot.links:
        mesh = _link_mesh(link, path.parent, use_collision)
        if mesh is not None and s != 1.0:
            mesh.apply_scale(s)
        links.append(Link(link.name, mesh))
    joints = []
    for j in robot.joints:
        origin = np.array(j.origin if j.origin is not None else np.eye(4), dtype=float)
        origin[:3, 3] *= s
        jtype, lower, upper = _joint_range(j, path, s, continuous_range, unlimited_revolute_range)
        axis = j.axis if j.axis is not None else (1.0, 0.0, 0.0)
        joints.append(Joint(j.name, jtype, j.parent, j.child, origin, axis, lower, upper))
    obj = ArticulatedObject(path.parent.name, links, joints, category_of(path))
    if not obj.movable_joints:
        log.warning("URDF %s has no movable joint", path)
        return obj
    obj.front = front_side(obj)  # a URDF's frame does not say where its front is
    return obj
