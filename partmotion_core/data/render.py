"""Pictures of samples: a contact sheet of I1, I2, I3 coloured by moving part."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

# Static part grey, outliers black, movable joints 0.. in distinct colours.
_PART_COLOURS = np.array(
    [[0.1, 0.45, 0.85], [0.9, 0.35, 0.1], [0.2, 0.7, 0.3], [0.7, 0.2, 0.7], [0.9, 0.75, 0.1]]
)


def part_colours(labels: np.ndarray) -> np.ndarray:
    colours = np.tile([0.65, 0.65, 0.65], (len(labels), 1))
    moving = labels >= 0
    colours[moving] = _PART_COLOURS[labels[moving] % len(_PART_COLOURS)]
    colours[labels == -2] = 0.0
    return colours


def draw_cloud(ax, points: np.ndarray, labels: np.ndarray | None, title: str, max_points: int = 1500) -> None:
    """A 3D scatter on a fixed, equal-aspect canonical cube (the canonical frame spans ~[-0.5, 0.5])."""
    step = max(1, len(points) // max_points)
    p = points[::step]
    c = part_colours(labels[::step]) if labels is not None else "tab:blue"
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=c, s=1.5, depthshade=False)
    for set_lim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        set_lim(-0.55, 0.55)
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(title, fontsize=7)
    ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])


def contact_sheet(
    data: dict[str, np.ndarray], out: str | Path, rows: int = 8, per_category: bool = True
) -> Path:
    """Rows of (I1, I2, I3) for up to `rows` samples, one per category first when asked."""
    n = len(data["points1"])
    if n == 0:
        raise ValueError("no samples to draw")
    if per_category:
        _, first = np.unique(data["category"], return_index=True)
        rest = [i for i in range(n) if i not in set(first)]
        chosen = (list(np.sort(first)) + rest)[:rows]
    else:
        chosen = list(range(min(rows, n)))
    fig = plt.figure(figsize=(7.5, 2.5 * len(chosen)))
    for r, i in enumerate(chosen):
        mask = data["joint_mask"][i]
        for c, k in enumerate("123"):
            pose = np.array2string(data[f"pose{k}"][i][mask], precision=2)
            draw_cloud(
                _axes(fig, len(chosen), 3, 3 * r + c),
                data[f"points{k}"][i],
                data[f"labels{k}"][i],
                f"{data['object_id'][i]}  I{k}  φ{k}={pose}",
            )
    return _save(fig, out, dpi=110)


def _axes(fig, rows: int, cols: int, k: int):
    ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
    ax.view_init(elev=25, azim=-60)
    return ax


def _save(fig, out: str | Path, dpi: int) -> Path:
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def prediction_sheet(
    data: dict[str, np.ndarray], predictions: dict[str, np.ndarray], out: str | Path, indices: list[int]
) -> Path:
    """Rows of I1, I2, each method's prediction at φ3 and the truth (I1's points at φ3)."""
    cols = 3 + len(predictions)
    fig = plt.figure(figsize=(2.5 * cols, 2.5 * len(indices)))
    for r, i in enumerate(indices):
        mask = data["joint_mask"][i]
        pose = lambda k: np.array2string(data[f"pose{k}"][i][mask], precision=2)
        panels = [(data["points1"][i], f"I1 φ1={pose(1)}"), (data["points2"][i], f"I2 φ2={pose(2)}")]
        panels += [(pred[r], f"{name} at φ3={pose(3)}") for name, pred in predictions.items()]
        panels += [(data["target1"][i], "truth at φ3")]
        for c, (pts, title) in enumerate(panels):
            labels = data["labels2"][i] if c == 1 else data["labels1"][i]
            draw_cloud(
                _axes(fig, len(indices), cols, r * cols + c),
                pts,
                labels,
                f"{data['object_id'][i]}\n{title}" if c == 0 else title,
            )
    return _save(fig, out, dpi=100)


# One joint's drawing in an articulation panel: a polyline (K, 3) in the cloud's frame, what it
# is ("axis": an arrow along the joint's axis; "sweep": the far corner's path; "text": a label
# at the single point) and the text.
Drawing = tuple[np.ndarray, str, str]


def articulation_sheet(
    points: np.ndarray,
    panels: list[tuple[str, np.ndarray, list[Drawing]]],
    out: str | Path,
    views: tuple[tuple[float, float], ...] = ((25, -60), (70, -90)),
) -> Path:
    """The joints drawn on one cloud, panel beside panel (estimated, truth), each from `views`
    (elevation, azimuth): points coloured by part label (0 static, j + 1 moved by joint j), each
    joint's axis as an arrow, its sweep as a line, its name beside it, as RViz shows the node's
    markers. Any metric frame: centred and scaled like the canonical frame for drawing."""
    lo, hi = points.min(0), points.max(0)
    centre, scale = (lo + hi) / 2, float((hi - lo).max()) or 1.0

    def canon(x):
        return (np.asarray(x, float) - centre) / scale

    fig = plt.figure(figsize=(3.6 * len(panels), 3.4 * len(views)))
    for r, (elev, azim) in enumerate(views):
        for c, (title, labels, drawings) in enumerate(panels):
            ax = fig.add_subplot(len(views), len(panels), r * len(panels) + c + 1, projection="3d")
            ax.view_init(elev=elev, azim=azim)
            draw_cloud(ax, canon(points), np.asarray(labels) - 1, title if r == 0 else "")
            for line, kind, text in drawings:
                p = canon(line)
                if kind == "axis":
                    head = 0.2 * (p[-1] - p[-2])
                    ax.plot(*p.T, color="k", lw=2.2)
                    ax.quiver(*(p[-1] - head), *head, color="k", lw=2.2, arrow_length_ratio=1.0)
                elif kind == "sweep":
                    ax.plot(*p.T, color="crimson", lw=1.4)
                    ax.scatter(*p[-1], color="crimson", s=12, depthshade=False)
                else:
                    ax.text(*p[0], text, fontsize=6)
    return _save(fig, out, dpi=120)
