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

RAY_SPACINGS = 1.0  # a ray's width: this many point spacings at the view's median range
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

    def __init__(self, points: np.ndarray, viewpoint: np.ndarray, gap: float):
        self.viewpoint = np.asarray(viewpoint, float)
        rays = points - self.viewpoint
        self.range = np.linalg.norm(rays, axis=1)
        self.tree = cKDTree(rays / np.maximum(self.range, 1e-12)[:, None])
        self.spacing = gap / max(float(np.median(self.range)), 1e-12)  # a spacing's angle, radians
        self.depth = DEPTH_SPACINGS * gap

    def hidden(self, x: np.ndarray) -> np.ndarray:
        """Which points of x this view could not see: behind most of what it saw along their rays
        (its points within a ray's width, nearer the sensor by more than the depth margin)."""
        rays = x - self.viewpoint
        r = np.linalg.norm(rays, axis=1)
        dist, idx = self.tree.query(
            rays / np.maximum(r, 1e-12)[:, None],
            k=RAY_NEIGHBOURS,
            distance_upper_bound=RAY_SPACINGS * self.spacing,
        )
        found = np.isfinite(dist)
        seen = np.where(found, self.range[np.minimum(idx, len(self.range) - 1)], np.inf)
        front = (seen < (r - self.depth)[:, None]).sum(1)
        return found.any(1) & (front >= HIDDEN_SHARE * found.sum(1))
