"""Figures of a trained model: its motion field (the paper's Figure 7) and pose strips, and of
any method with several joints moving: the parts and axes it fitted beside the true ones.

The decoded transformation is defined at any point of space, not only on the observed surface:
the motion field draws it on a lattice around the part, in 3D and on a slice across the hinge.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from partmotion_core.data.render import _PART_COLOURS, _axes, _save, draw_cloud, part_colours  # noqa: E402
from partmotion_core.evaluation import EvalMethod, encode_sample, moving_joints  # noqa: E402
from partmotion_core.predictor import PairState, Predictor  # noqa: E402


def _displacement(predictor: Predictor, state: PairState, xyz: np.ndarray, pose3: np.ndarray) -> np.ndarray:
    """Where the decoded motion takes each of the points xyz at pose3, less where they are."""
    return predictor.predict(state, pose3[None], points=xyz)[0] - xyz


def motion_field_figure(predictor: Predictor, data: dict, i: int, out: str | Path) -> Path:
    """Arrows of the decoded motion from φ1 to φ2 of sample i: on lattice points near the object
    (3D), and on the plane across the first joint's axis through the object's centre (2D)."""
    state = encode_sample(predictor, data, i)
    p1, labels = data["points1"][i], data["labels1"][i]
    pose3 = data["pose2"][i][: state.n_joints]
    axis = data["joint_axis"][i][0] / np.linalg.norm(data["joint_axis"][i][0])
    hinge = data["joint_point"][i][0]

    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.view_init(elev=25, azim=-60)
    g = np.linspace(-0.5, 0.5, 11)
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    near = np.min(np.linalg.norm(lattice[:, None] - p1[None, ::8], axis=-1), axis=1) < 0.12
    lattice = lattice[near]
    d = _displacement(predictor, state, lattice, pose3)
    step = max(1, len(p1) // 1200)
    ax.scatter(*p1[::step].T, c=part_colours(labels[::step]), s=1, alpha=0.35, depthshade=False)
    ax.quiver(
        *lattice.T, *d.T, length=1.0, normalize=False, color="crimson", linewidth=0.6, arrow_length_ratio=0.25
    )
    ax.plot(*np.stack([hinge - 0.6 * axis, hinge + 0.6 * axis]).T, "k--", lw=1)
    for set_lim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        set_lim(-0.55, 0.55)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
    ax.set_title(f"{data['object_id'][i]}: decoded motion φ1→φ2 on a lattice (true axis dashed)", fontsize=8)

    # the slice: a plane orthogonal to the axis through the foot of the object's centre on it
    u = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    centre = p1.mean(0)
    s = np.linspace(-0.5, 0.5, 21)  # inside the grid (its extent is 0.6)
    a, b = np.meshgrid(s, s, indexing="ij")
    plane = centre + a.reshape(-1, 1) * u + b.reshape(-1, 1) * v
    d = _displacement(predictor, state, plane, pose3)
    ax2 = fig.add_subplot(1, 2, 2)
    slab = np.abs((p1 - centre) @ axis) < 0.05
    ax2.scatter((p1[slab] - centre) @ u, (p1[slab] - centre) @ v, c=part_colours(labels[slab]), s=2)
    ax2.quiver(
        a.reshape(-1),
        b.reshape(-1),
        d @ u,
        d @ v,
        color="crimson",
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.003,
    )
    h = hinge - centre
    ax2.plot(h @ u, h @ v, "kx", ms=10, mew=2, label="true hinge axis")
    ax2.set_aspect("equal")
    ax2.set_xlim(-0.55, 0.55), ax2.set_ylim(-0.55, 0.55)
    ax2.legend(fontsize=7, loc="upper right")
    ax2.set_title("slice across the hinge: in-plane motion (points of I1 within ±0.05)", fontsize=8)
    return _save(fig, out, dpi=110)


def pose_strip_figure(
    predictor: Predictor, data: dict, indices: list[int], out: str | Path, steps: int = 6
) -> Path:
    """Per sample: I1, I2, then the prediction at `steps` poses across the first joint's range,
    each marked interpolation (between φ1 and φ2) or extrapolation."""
    cols = 2 + steps
    fig = plt.figure(figsize=(1.9 * cols, 2.1 * len(indices)))
    for r, i in enumerate(indices):
        state = encode_sample(predictor, data, i)
        j = state.n_joints
        p1, p2 = data["pose1"][i][:j], data["pose2"][i][:j]
        lo, hi = data["joint_limits"][i][0]
        draw_cloud(
            _axes(fig, len(indices), cols, r * cols),
            data["points1"][i],
            data["labels1"][i],
            f"{data['object_id'][i]}\nI1 φ1={p1[0]:.2f}",
        )
        draw_cloud(
            _axes(fig, len(indices), cols, r * cols + 1),
            data["points2"][i],
            data["labels2"][i],
            f"I2 φ2={p2[0]:.2f}",
        )
        for c, q in enumerate(np.linspace(lo, hi, steps)):
            pose3 = p1.copy()
            pose3[0] = q
            if j > 1:  # other joints move in proportion, as between the two frames
                pose3[1:] = p1[1:] + (q - p1[0]) / (p2[0] - p1[0]) * (p2[1:] - p1[1:])
            moved = predictor.predict(state, pose3[None])[0]  # cloud1: its features are cached
            inside = min(p1[0], p2[0]) <= q <= max(p1[0], p2[0])
            draw_cloud(
                _axes(fig, len(indices), cols, r * cols + 2 + c),
                moved,
                data["labels1"][i],
                f"φ3={q:.2f} ({'interp' if inside else 'extrap'})",
            )
    return _save(fig, out, dpi=90)


def several_joints_figure(method: EvalMethod, data: dict, indices: list[int], out: str | Path) -> Path:
    """Per sample (several joints moving): I1 and I2 coloured by their true parts; I1 coloured by
    the parts a fit method (evaluation.EvalMethod) found, with its axes, beside the true parts and
    axes; its prediction at φ3 coloured by its parts, beside the truth. A part taken by the wrong
    joint shows in the fitted panel's colours, a joint that fell back by its dashed axis."""
    cols = 6
    fig = plt.figure(figsize=(2.5 * cols, 2.6 * len(indices)))
    moved = moving_joints(data)
    for r, i in enumerate(indices):
        prediction, joints, _ = method(data, i)
        fitted = joints[0].labels - 1 if joints else np.full(len(data["points1"][i]), -1)
        mask = data["joint_mask"][i]
        pose = lambda k: np.array2string(data[f"pose{k}"][i][mask], precision=2)  # noqa: E731
        true_axes = [
            (j, data["joint_type"][i][j] == 1, data["joint_axis"][i][j], data["joint_point"][i][j], False)
            for j in np.flatnonzero(moved[i])
        ]
        found_axes = [(jt.joint, jt.type == "prismatic", jt.axis, jt.pivot, jt.fallback) for jt in joints]
        panels = [
            (data["points1"][i], data["labels1"][i], f"{data['object_id'][i]}\nI1 φ1={pose(1)}", []),
            (data["points2"][i], data["labels2"][i], f"I2 φ2={pose(2)}", []),
            (data["points1"][i], fitted, "fitted parts and axes", found_axes),
            (data["points1"][i], data["labels1"][i], "true parts and axes", true_axes),
            (prediction, fitted, f"prediction at φ3={pose(3)}", []),
            (data["target1"][i], data["labels1"][i], "truth at φ3", []),
        ]
        for c, (points, labels, title, axes) in enumerate(panels):
            ax = _axes(fig, len(indices), cols, r * cols + c)
            draw_cloud(ax, points, labels, title)
            for j, slide, axis, pivot, fallback in axes:
                _draw_axis(
                    ax,
                    points[labels == j],
                    slide,
                    np.asarray(axis, float),
                    np.asarray(pivot, float),
                    j,
                    fallback,
                )
    return _save(fig, out, dpi=100)


def _draw_axis(
    ax, part: np.ndarray, slide: bool, axis: np.ndarray, pivot: np.ndarray, j: int, fallback: bool
):
    """A joint's axis as a line in its part's colour, as long as the part: a hinge's through its
    pivot beside the part, a slide's through the part's centre."""
    centre = part.mean(0) if len(part) else pivot
    length = float(np.ptp(part, axis=0).max()) if len(part) > 1 else 0.3
    axis = axis / np.linalg.norm(axis)
    mid = centre if slide else pivot + axis * float((centre - pivot) @ axis)
    ends = np.stack([mid - 0.6 * length * axis, mid + 0.6 * length * axis])
    colour = _PART_COLOURS[j % len(_PART_COLOURS)] * 0.7  # darker than the part's points
    ax.plot(*ends.T, color=colour, lw=2.4, ls="--" if fallback else "-")


def camera_figure(predictor, data: dict, indices: list[int], out: str | Path) -> Path:
    """Per sample (a camera that moved): the two frames as the sensor gave them (I1 grey, I2
    blue), I2 brought into I1's frame by the camera motion the method found, and its prediction
    of I1 at φ3 (red) beside the truth (grey)."""
    fig = plt.figure(figsize=(7.5, 2.6 * len(indices)))
    for r, i in enumerate(indices):
        state = encode_sample(predictor, data, i)
        c = state.camera
        p1, p2 = data["points1"][i], data["points2"][i]
        pred = predictor.predict(state, data["pose3"][i][None, : state.n_joints])[0]
        panels = (
            ((p1, p2), f"{data['object_id'][i]}: the frames as seen"),
            ((p1, p2 @ c.rotation.T + c.translation), f"registered ({c.source}, {c.angle_deg:.1f}°)"),
            ((data["target1"][i], pred), "prediction at φ3 (red), truth (grey)"),
        )
        for k, ((a, b), title) in enumerate(panels):
            ax = _axes(fig, len(indices), 3, r * 3 + k)
            step = max(1, len(a) // 1500)
            ax.scatter(*a[::step].T, c="0.6", s=1, depthshade=False)
            ax.scatter(*b[::step].T, c="tab:blue" if k < 2 else "crimson", s=1, depthshade=False)
            for set_lim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
                set_lim(-0.8, 0.8)
            ax.set_box_aspect((1, 1, 1))
            ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])
            ax.set_title(title, fontsize=7)
    return _save(fig, out, dpi=90)
