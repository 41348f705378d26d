"""Observations of a posed object: placement in the sensor frame, full or single-view clouds, noise.

The sensor frame has +z up (gravity along -z). Every observation keeps, for each point, the
surface draw it came from (link and link-frame position), so the generator knows where any
observed point goes at another joint vector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from partmotion_core.data.articulated import ArticulatedObject, SurfaceDraw
from partmotion_core.data.clutter import CLUTTER_SHARE
from partmotion_core.rigid import rotation_about

OUTLIER = -2  # label of points that belong to no link (outliers, flying pixels)
# Nguyen, Izadi, Lovell 2012 (Kinect): axial sigma about 1.2 mm + 1.9 mm per m² of range
RANGE_NOISE = (0.0012, 0.0019)
EDGE_NEIGHBOURS = 8
EDGE_JUMP = 0.05  # a depth jump of this fraction of the extent between neighbouring rays is an edge


@dataclass(frozen=True)
class ObservationConfig:
    points: int = 2048
    partial: bool = False  # single view from a camera per frame, by ray casting
    fixed_camera: bool = (
        False  # with partial: one camera for every frame of a sample (a robot standing still)
    )
    depth_noise: float = 0.0  # Gaussian sigma (metres) along each single-view point's camera ray
    # sigma grows by this times the range squared (1/m): structured-light and ToF cameras
    depth_noise_quadratic: float = 0.0
    flying_pixels: float = 0.0  # fraction of points thrown between the surfaces at depth edges
    clutter: tuple[str, ...] = ()  # of data.clutter.CLUTTER_KINDS
    noise: float = 0.0  # Gaussian sigma as a fraction of the object's largest extent
    outliers: float = 0.0  # fraction of points replaced by uniform outliers around the object
    max_tilt_deg: float = 5.0


def random_placement(rng: np.random.Generator, max_tilt_deg: float = 5.0) -> np.ndarray:
    """Object -> sensor transform: any yaw about +z, a small tilt, an offset from the sensor."""
    yaw = rotation_about(np.array([0.0, 0.0, 1.0]), rng.uniform(0, 2 * np.pi))
    tilt_axis = np.array([*rng.normal(size=2), 0.0])
    tilt_axis /= np.linalg.norm(tilt_axis)
    tilt = rotation_about(tilt_axis, np.deg2rad(rng.uniform(0, max_tilt_deg)))
    t = np.eye(4)
    t[:3, :3] = tilt @ yaw
    t[:3, 3] = [rng.uniform(1.0, 3.0), rng.uniform(-1.0, 1.0), rng.uniform(-0.8, 0.2)]
    return t


def random_camera(
    rng: np.random.Generator, obj: ArticulatedObject, q: np.ndarray, placement: np.ndarray
) -> np.ndarray:
    """A camera position looking at the centre of the placed object at joint positions q, from its
    front hemisphere (obj.front: axis and sign, object frame), 1.5 to 3 extents away."""
    b = obj.bounds(q)
    center = placement[:3, :3] @ b.mean(axis=0) + placement[:3, 3]
    extent = float((b[1] - b[0]).max())
    axis, sign = obj.front
    azimuth = np.arctan2(sign if axis == 1 else 0.0, sign if axis == 0 else 0.0) + rng.uniform(-1.2, 1.2)
    elevation = rng.uniform(0.15, 0.8)
    r = extent * rng.uniform(1.5, 3.0)
    local = r * np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    return center + placement[:3, :3] @ local


@dataclass
class Observation:
    points: np.ndarray  # (N, 3) sensor frame, noise and outliers included
    draw: SurfaceDraw  # where each point came from (outliers: link of the root, flagged below)
    outlier: np.ndarray  # (N,) bool
    camera: np.ndarray | None  # (3,) for single views
    clutter: np.ndarray  # (N,) bool: the point lies on clutter, not on the object


def _visible(
    obj: ArticulatedObject, q, placement: np.ndarray, draw: SurfaceDraw, camera: np.ndarray
) -> np.ndarray:
    points, normals = obj.pose_points(draw, q)
    points = points @ placement[:3, :3].T + placement[:3, 3]
    normals = normals @ placement[:3, :3].T
    to_cam = camera - points
    dist = np.linalg.norm(to_cam, axis=1)
    facing = np.einsum("ij,ij->i", normals, to_cam) > 0
    mesh = obj.mesh_at(q)
    mesh.apply_transform(placement)
    idx = np.flatnonzero(facing)
    visible = np.zeros(len(points), dtype=bool)
    if idx.size == 0:
        return visible
    directions = -to_cam[idx] / dist[idx, None]
    origins = np.repeat(camera[None], idx.size, axis=0)
    hits, ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    first = np.full(idx.size, np.inf)
    first[ray] = np.linalg.norm(hits - camera, axis=1)
    tol = 1e-3 * float(mesh.scale)
    visible[idx] = first >= dist[idx] - tol
    return visible


def _draw(
    obj: ArticulatedObject,
    q,
    placement: np.ndarray,
    n: int,
    rng: np.random.Generator,
    camera: np.ndarray | None,
    links: np.ndarray | None,
    at_least: int,
) -> SurfaceDraw:
    """n surface points of the links marked in `links` (all: None), those seen from the camera
    for single views; fewer, down to at_least, when the camera sees too little of them."""
    if camera is None:
        return obj.sample_surface(n, rng, links)
    kept_local, kept_link, kept_normal = [], [], []
    for _ in range(8):
        draw = obj.sample_surface(4 * n, rng, links)
        vis = _visible(obj, q, placement, draw, camera)
        kept_local.append(draw.local[vis])
        kept_link.append(draw.link[vis])
        kept_normal.append(draw.normal[vis])
        if sum(len(k) for k in kept_link) >= n:
            break
    found = sum(len(k) for k in kept_link)
    if found < at_least:
        raise RuntimeError(f"{obj.name}: too few surface points visible from camera {camera}")
    return SurfaceDraw(
        np.concatenate(kept_local)[:n], np.concatenate(kept_link)[:n], np.concatenate(kept_normal)[:n]
    )


def _flying_pixels(points: np.ndarray, camera: np.ndarray, fraction: float, extent: float, rng) -> np.ndarray:
    """Indices of points at depth edges thrown to a range between their own and a neighbouring
    ray's (in place), as a depth camera's mixed pixels are; at most fraction of all points."""
    ray = points - camera
    reach = np.linalg.norm(ray, axis=1)
    direction = ray / reach[:, None]
    _, nb = cKDTree(direction).query(direction, k=EDGE_NEIGHBOURS + 1)
    jump = reach[nb[:, 1:]] - reach[:, None]
    far = np.argmax(np.abs(jump), axis=1)
    edge = np.flatnonzero(np.abs(jump[np.arange(len(points)), far]) > EDGE_JUMP * extent)
    chosen = rng.permutation(edge)[: int(round(fraction * len(points)))]
    mix = rng.uniform(0.1, 0.9, size=len(chosen))
    new_reach = reach[chosen] + mix * jump[chosen, far[chosen]]
    points[chosen] = camera + direction[chosen] * new_reach[:, None]
    return chosen


def observe(
    obj: ArticulatedObject,
    q,
    placement: np.ndarray,
    cfg: ObservationConfig,
    rng: np.random.Generator,
    camera: np.ndarray | None = None,
    clutter: np.ndarray | None = None,
) -> Observation:
    """One cloud of cfg.points points of the object at q, in the sensor frame. With `clutter` (a
    mask over obj's links, see data.clutter), CLUTTER_SHARE of them lie on the static clutter, as
    many as the camera sees; a gripper is drawn with the object."""
    n = cfg.points
    if cfg.partial and camera is None:
        raise ValueError("a single-view observation needs a camera position")
    cam = camera if cfg.partial else None
    around = None if clutter is None else clutter & (obj.link_mover < 0)  # a gripper is drawn as its part
    if around is not None and around.any():
        extra = _draw(obj, q, placement, int(round(CLUTTER_SHARE * n)), rng, cam, around, 0)
        body = _draw(obj, q, placement, n - len(extra.link), rng, cam, ~around, n - len(extra.link))
        draw = SurfaceDraw(
            *(
                np.concatenate([a, b])
                for a, b in zip((body.local, body.link, body.normal), (extra.local, extra.link, extra.normal))
            )
        )
    else:
        draw = _draw(obj, q, placement, n, rng, cam, None, n)
    points, _ = obj.pose_points(draw, q)
    points = points @ placement[:3, :3].T + placement[:3, 3]
    outlier = np.zeros(n, dtype=bool)
    lo, hi = points.min(axis=0), points.max(axis=0)
    extent = float((hi - lo).max())
    if cfg.noise > 0:
        points = points + rng.normal(scale=cfg.noise * extent, size=points.shape)
    if camera is not None and (cfg.depth_noise > 0 or cfg.depth_noise_quadratic > 0):
        ray = points - camera  # a depth camera errs along its rays, more the farther it looks
        reach = np.linalg.norm(ray, axis=1, keepdims=True)
        sigma = cfg.depth_noise + cfg.depth_noise_quadratic * reach**2
        points = points + ray / reach * rng.normal(size=(n, 1)) * sigma
    if camera is not None and cfg.flying_pixels > 0:
        outlier[_flying_pixels(points, camera, cfg.flying_pixels, extent, rng)] = True
    if cfg.outliers > 0:
        thrown = rng.random(n) < cfg.outliers
        margin = 0.1 * extent
        points[thrown] = rng.uniform(lo - margin, hi + margin, size=(int(thrown.sum()), 3))
        outlier |= thrown
    on_clutter = np.zeros(n, dtype=bool) if clutter is None else clutter[draw.link]
    return Observation(points, draw, outlier, camera, on_clutter)


def moved_positions(
    obj: ArticulatedObject, obs: Observation, q_from, q_to, placement: np.ndarray
) -> np.ndarray:
    """Where each observed point is at q_to: its link's rigid motion applied to the observed point
    (noise moves with the surface it sits on; outliers stay where they are)."""
    before, after = obj.link_poses(q_from), obj.link_poses(q_to)
    rel = after @ np.linalg.inv(before)  # (L, 4, 4) motion of each link, object frame
    rel = placement @ rel @ np.linalg.inv(placement)  # the same motion in the sensor frame
    m = rel[obs.draw.link]
    moved = np.einsum("nij,nj->ni", m[:, :3, :3], obs.points) + m[:, :3, 3]
    moved[obs.outlier] = obs.points[obs.outlier]
    return moved


def point_labels(obj: ArticulatedObject, obs: Observation) -> np.ndarray:
    """Per point: index of the movable joint that moves it, -1 static, OUTLIER for outliers."""
    labels = obj.link_mover[obs.draw.link].astype(np.int8)
    labels[obs.outlier] = OUTLIER
    return labels
