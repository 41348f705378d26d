"""What a single view says about the other frame: a depth sensor sees along rays from its
viewpoint, so a point of one frame that lies behind the surface the other frame's sensor saw was
hidden from that sensor. Where the other frame shows nothing at such a point, it says nothing:
the point is unknown there, not moved (the inside of a cabinet behind a door that opened, the
inner face of a door seen only once it turned). Whole clouds (every surface, or views merged from
several sensors) have no such viewpoint; a viewpoint from which a cloud hides much of itself is
not its sensor's, and is not used.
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
# A single view hides few of its own points (only where it sees through thin parts, a rack's
# wires); a whole cloud seen from a viewpoint hides more (kitchen objects: single views at most
# 20 %, 9 % at the 90th percentile; whole clouds 6 % to 18 %, the median of those 18 %): the test
# keeps clouds in another frame (a map's, the sensor far away) from passing as views.
MAX_SELF_HIDDEN = 0.2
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

    def in_front(self, x: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
        """Per point of x, of the view's points along its ray (within `width` spacings): how many
        there are and how many lie nearer the sensor by more than the depth margin."""
        rays = x - self.viewpoint
        r = np.linalg.norm(rays, axis=1)
        dist, idx = self.tree.query(
            rays / np.maximum(r, 1e-12)[:, None], k=RAY_NEIGHBOURS, distance_upper_bound=width * self.spacing
        )
        found = np.isfinite(dist)
        seen = np.where(found, self.range[np.minimum(idx, len(self.range) - 1)], np.inf)
        return found.sum(1), (seen < (r - self.depth)[:, None]).sum(1)

    def hidden(self, x: np.ndarray) -> np.ndarray:
        """Which points of x this view could not see: behind most of what it saw along their rays."""
        found, front = self.in_front(x, RAY_SPACINGS)
        return (found > 0) & (front >= HIDDEN_SHARE * found)

    def self_hidden(self, points: np.ndarray) -> float:
        """The share of the view's own points that it hides."""
        return float(self.hidden(points).mean())


def single_view(points: np.ndarray, viewpoint: np.ndarray | None, gap: float) -> View | None:
    """The cloud's View from viewpoint where that is the cloud's sensor (it hides at most
    MAX_SELF_HIDDEN of its own points); None where no viewpoint is given or it is not."""
    if viewpoint is None:
        return None
    view = View(points, viewpoint, gap)
    return view if view.self_hidden(points) <= MAX_SELF_HIDDEN else None
