"""What a single view says about the other frame: a depth sensor sees along rays from its
viewpoint, so a point of one frame that lies behind the surface the other frame's sensor saw was
hidden from that sensor. Where the other frame shows nothing at such a point, it says nothing:
the point is unknown there, not moved (the inside of a cabinet behind a door that opened, the
inner face of a door seen only once it turned). Whole clouds (every surface, or views merged from
several sensors) have no viewpoint: the caller says so (None). No test on the cloud tells a
single view from a whole cloud: the kitchen objects' single views have as many points behind
others along a ray (seen through a rack's wires, beside the many depth edges) as their whole
clouds seen from a camera (docs/kitchen.md).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

RAY_SPACINGS = 1.0  # a view point's ray is this many of its local spacings wide
RAY_MAX_SPACINGS = 4.0  # and at most this many of the view's median spacings (a stray point)
DEPTH_SPACINGS = 3.0  # in front by more than this many spacings: hidden (depth noise, thin parts)
RAY_NEIGHBOURS = 8  # the view's points looked at along each ray
# hidden: behind most of what the view saw along the ray (a background point beside a part's
# silhouette has the part in front of only some of its ray's neighbours)
HIDDEN_SHARE = 0.5
# a point hidden from the other frame's sensor costs at most this many spacings to stay: it is
# never evidence of motion, and a motion that explains it still gains (fit/joint_fit.py)
UNKNOWN_SPACINGS = 2.0


class View:
    """A cloud as its sensor at `viewpoint` saw it: per point its ray direction and range."""

    def __init__(self, points: np.ndarray, viewpoint: np.ndarray, gap: float, local: np.ndarray):
        """local: per point its local spacing (a sparse surface, seen far or at a slant, covers
        more of the view per point than the median spacing says)."""
        self.viewpoint = np.asarray(viewpoint, float)
        rays = points - self.viewpoint
        self.range = np.maximum(np.linalg.norm(rays, axis=1), 1e-12)
        self.tree = cKDTree(rays / self.range[:, None])
        spacing = gap / float(np.median(self.range))  # the median spacing's angle, radians
        # per point the angle its ray covers
        self.width = np.minimum(RAY_SPACINGS * local / self.range, RAY_MAX_SPACINGS * spacing)
        self.depth = DEPTH_SPACINGS * gap

    def hidden(self, x: np.ndarray) -> np.ndarray:
        """Which points of x this view could not see: behind most of what it saw along their rays
        (its points whose rays' widths reach them, nearer the sensor by more than the depth margin)."""
        rays = x - self.viewpoint
        r = np.linalg.norm(rays, axis=1)
        dist, idx = self.tree.query(
            rays / np.maximum(r, 1e-12)[:, None],
            k=RAY_NEIGHBOURS,
            distance_upper_bound=float(self.width.max()),
        )
        idx = np.minimum(idx, len(self.range) - 1)
        found = dist <= self.width[idx]
        seen = np.where(found, self.range[idx], np.inf)
        front = (seen < (r - self.depth)[:, None]).sum(1)
        return found.any(1) & (front >= HIDDEN_SHARE * found.sum(1))
