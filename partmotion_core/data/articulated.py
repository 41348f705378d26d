"""Articulated objects: links with meshes, joints, forward kinematics and surface sampling.

Conventions follow URDF: a joint's `origin` maps the joint frame into its parent link's frame,
the child link's frame is origin · motion(axis, q), and `axis` is a unit vector in the joint
frame. Surface points are drawn once in each link's own frame and then posed, so the same draw
posed at two joint vectors differs by exactly the links' rigid motions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from partmotion_core.rigid import rotation_about

REVOLUTE, PRISMATIC, CONTINUOUS, FIXED = "revolute", "prismatic", "continuous", "fixed"
MOVABLE = (REVOLUTE, PRISMATIC, CONTINUOUS)


@dataclass
class Link:
    name: str
    mesh: trimesh.Trimesh | None = None  # in the link's own frame; None for frames without geometry


@dataclass
class Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray = field(default_factory=lambda: np.eye(4))  # joint frame in parent frame
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    lower: float = 0.0
    upper: float = 0.0

    def __post_init__(self) -> None:
        if self.type not in MOVABLE + (FIXED,):
            raise ValueError(f"joint '{self.name}' has unsupported type '{self.type}'")
        self.origin = np.asarray(self.origin, dtype=np.float64)
        axis = np.asarray(self.axis, dtype=np.float64)
        norm = np.linalg.norm(axis)
        if self.type != FIXED and norm < 1e-9:
            raise ValueError(f"joint '{self.name}' has a zero axis")
        self.axis = axis / norm if norm > 0 else axis
        if self.type != FIXED and self.upper < self.lower:
            raise ValueError(f"joint '{self.name}' has lower limit {self.lower} above upper {self.upper}")

    @property
    def is_prismatic(self) -> bool:
        return self.type == PRISMATIC

    def motion(self, q: float) -> np.ndarray:
        """The 4×4 motion of the child about/along the axis at position q."""
        m = np.eye(4)
        if self.type == PRISMATIC:
            m[:3, 3] = self.axis * q
        elif self.type in (REVOLUTE, CONTINUOUS):
            m[:3, :3] = rotation_about(self.axis, q)
        return m


@dataclass
class SurfaceDraw:
    """Points drawn on the links' surfaces, each in its own link's frame."""

    local: np.ndarray  # (N, 3)
    link: np.ndarray  # (N,) index into ArticulatedObject.link_names
    normal: np.ndarray  # (N, 3) face normals, link frame


class ArticulatedObject:
    """A kinematic tree of links and joints; q is a vector over `movable_joints`."""

    def __init__(
        self,
        name: str,
        links: list[Link],
        joints: list[Joint],
        category: str = "",
        front: tuple[int, float] = (1, -1.0),
    ):
        # front: the horizontal side (axis, sign) a robot looks at, object frame; -y for ours
        self.name, self.category, self.front = name, category, front
        self.links = {link.name: link for link in links}
        if len(self.links) != len(links):
            raise ValueError(f"object '{name}' has duplicate link names")
        self.joints = list(joints)
        children = [j.child for j in self.joints]
        if len(set(children)) != len(children):
            raise ValueError(f"object '{name}': a link has two parent joints")
        for j in self.joints:
            for end in (j.parent, j.child):
                if end not in self.links:
                    raise ValueError(f"joint '{j.name}' refers to unknown link '{end}'")
        roots = [n for n in self.links if n not in children]
        if len(roots) != 1:
            raise ValueError(f"object '{name}' must have exactly one root link, found {roots}")
        self.root = roots[0]
        self.link_names = list(self.links)
        self.movable_joints = [j for j in self.joints if j.type in MOVABLE]
        self._parent_joint = {j.child: j for j in self.joints}
        self._order = self._topological_links()
        # For each link: index of the deepest movable joint above it (-1: static part).
        self.link_mover = np.array([self._mover(n) for n in self.link_names], dtype=np.int64)
        self._mesh_arrays = self._prepare_meshes()

    # -- kinematics -------------------------------------------------------------------------
    def _topological_links(self) -> list[str]:
        order, frontier = [], [self.root]
        while frontier:
            link = frontier.pop()
            order.append(link)
            frontier.extend(j.child for j in self.joints if j.parent == link)
        if len(order) != len(self.links):
            raise ValueError(f"object '{self.name}' has links not connected to the root")
        return order

    def _mover(self, link: str) -> int:
        while link in self._parent_joint:
            j = self._parent_joint[link]
            if j.type in MOVABLE:
                return self.movable_joints.index(j)
            link = j.parent
        return -1

    def moved_by(self, joint_index: int) -> np.ndarray:
        """Boolean mask over links: those in the subtree of the given movable joint."""
        joint = self.movable_joints[joint_index]
        inside = {joint.child}
        for link in self._order:  # parents come before children
            pj = self._parent_joint.get(link)
            if pj is not None and pj.parent in inside:
                inside.add(link)
        return np.array([n in inside for n in self.link_names])

    @property
    def limits(self) -> np.ndarray:
        """(J, 2) lower/upper limits of the movable joints."""
        return np.array([[j.lower, j.upper] for j in self.movable_joints], dtype=np.float64).reshape(-1, 2)

    def check_q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape[0] != len(self.movable_joints):
            raise ValueError(
                f"object '{self.name}' has {len(self.movable_joints)} movable joints, got {q.shape[0]} values"
            )
        return q

    def link_poses(self, q) -> np.ndarray:
        """(L, 4, 4) pose of every link in the object (root) frame at joint vector q."""
        q = self.check_q(q)
        index = {j.name: i for i, j in enumerate(self.movable_joints)}
        poses = {self.root: np.eye(4)}
        for link in self._order[1:]:
            j = self._parent_joint[link]
            motion = j.motion(q[index[j.name]]) if j.name in index else np.eye(4)
            poses[link] = poses[j.parent] @ j.origin @ motion
        return np.stack([poses[n] for n in self.link_names])

    def joint_frames(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Axis direction (J, 3) and a point on each axis (J, 3), object frame, at q."""
        poses = dict(zip(self.link_names, self.link_poses(q)))
        dirs, points = [], []
        for j in self.movable_joints:
            frame = poses[j.parent] @ j.origin
            dirs.append(frame[:3, :3] @ j.axis)
            points.append(frame[:3, 3])
        return np.array(dirs).reshape(-1, 3), np.array(points).reshape(-1, 3)

    # -- geometry ---------------------------------------------------------------------------
    def _prepare_meshes(self):
        """Per-link triangle arrays and face areas for fast area-weighted sampling."""
        tris, areas, normals, owner = [], [], [], []
        for i, name in enumerate(self.link_names):
            mesh = self.links[name].mesh
            if mesh is None or len(mesh.faces) == 0:
                continue
            t = np.asarray(mesh.triangles, dtype=np.float64)
            tris.append(t)
            areas.append(np.asarray(mesh.area_faces, dtype=np.float64))
            normals.append(np.asarray(mesh.face_normals, dtype=np.float64))
            owner.append(np.full(len(t), i))
        if not tris:
            raise ValueError(f"object '{self.name}' has no geometry")
        area = np.concatenate(areas)
        return np.concatenate(tris), area, np.concatenate(normals), np.concatenate(owner)

    def sample_surface(
        self, n: int, rng: np.random.Generator, links: np.ndarray | None = None
    ) -> SurfaceDraw:
        """n points uniformly over the surface (area-weighted) of every link, or of those marked in
        `links` (a mask over link_names), each point in its link's frame."""
        tris, area, normals, owner = self._mesh_arrays
        if links is not None:
            area = np.where(links[owner], area, 0.0)
            if area.sum() <= 0:
                raise ValueError(f"object '{self.name}': the links asked for have no surface")
        cdf = np.cumsum(area) / area.sum()
        face = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), len(cdf) - 1)
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        t = tris[face]
        local = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
        return SurfaceDraw(local, owner[face], normals[face])

    def pose_points(self, draw: SurfaceDraw, q) -> tuple[np.ndarray, np.ndarray]:
        """Points and normals of a draw in the object frame at q."""
        poses = self.link_poses(q)[draw.link]
        points = np.einsum("nij,nj->ni", poses[:, :3, :3], draw.local) + poses[:, :3, 3]
        normals = np.einsum("nij,nj->ni", poses[:, :3, :3], draw.normal)
        return points, normals

    def mesh_at(self, q) -> trimesh.Trimesh:
        """All link meshes posed at q as one mesh (for ray casting and rendering)."""
        meshes = []
        for pose, name in zip(self.link_poses(q), self.link_names):
            mesh = self.links[name].mesh
            if mesh is not None and len(mesh.faces):
                m = mesh.copy()
                m.apply_transform(pose)
                meshes.append(m)
        return trimesh.util.concatenate(meshes)

    def bounds(self, q) -> np.ndarray:
        return self.mesh_at(q).bounds


def swept_bounds(obj: ArticulatedObject, samples: int = 6, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(bounds with every joint at its lower limit, bounds over the joints' whole ranges)."""
    rng = np.random.default_rng(seed)
    lo, hi = obj.limits[:, 0], obj.limits[:, 1]
    rest = obj.bounds(lo)
    qs = [hi] + [lo + rng.random(len(lo)) * (hi - lo) for _ in range(samples)]
    swept = np.stack([rest] + [obj.bounds(q) for q in qs])
    return rest, np.stack([swept[:, 0].min(axis=0), swept[:, 1].max(axis=0)])


def front_side(obj: ArticulatedObject) -> tuple[int, float]:
    """The horizontal side (axis, sign) the moving parts sweep out of the closed bounds most: where
    a door or drawer opens, so where a robot stands (a URDF's own frame says nothing of it)."""
    rest, swept = swept_bounds(obj)
    sides = ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0))
    out = [swept[1, a] - rest[1, a] if s > 0 else rest[0, a] - swept[0, a] for a, s in sides]
    return sides[int(np.argmax(out))]
