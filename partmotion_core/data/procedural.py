"""Procedural articulated objects: the paper's eight categories, and storage cabinets.

Every generator draws dimensions, proportions, thicknesses, handles and joint placement from a
numpy Generator, so `make_object(category, seed)` gives a distinct instance per seed. Objects are
built in metres, z up, front facing -y, resting on z = 0; joint ranges follow real objects.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from partmotion_core.data.articulated import PRISMATIC, REVOLUTE, ArticulatedObject, Joint, Link


def box(size, center) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=size, transform=trimesh.transformations.translation_matrix(center))


def merge(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.util.concatenate([m for m in meshes if m is not None])


def open_box(size, center, wall: float, open_side: str) -> trimesh.Trimesh:
    """A hollow box of five panels, open on one side ('front' is -y, 'top' is +z)."""
    w, d, h = size
    cx, cy, cz = center
    panels = {
        "left": box((wall, d, h), (cx - w / 2 + wall / 2, cy, cz)),
        "right": box((wall, d, h), (cx + w / 2 - wall / 2, cy, cz)),
        "bottom": box((w - 2 * wall, d, wall), (cx, cy, cz - h / 2 + wall / 2)),
        "top": box((w - 2 * wall, d, wall), (cx, cy, cz + h / 2 - wall / 2)),
        "back": box((w - 2 * wall, wall, h - 2 * wall), (cx, cy + d / 2 - wall / 2, cz)),
        "front": box((w - 2 * wall, wall, h - 2 * wall), (cx, cy - d / 2 + wall / 2, cz)),
    }
    del panels[open_side]
    return merge(*panels.values())


def bar_handle(rng, length: float, center, vertical: bool, out: float = -1.0) -> trimesh.Trimesh:
    """A bar handle standing off a panel face along y (out = -1: in front of the panel)."""
    stand = rng.uniform(0.02, 0.045)
    thick = rng.uniform(0.012, 0.025)
    cx, cy, cz = center
    y = cy + out * stand
    if vertical:
        bar = box((thick, thick, length), (cx, y, cz))
        posts = [
            box((thick, stand, thick), (cx, cy + out * stand / 2, cz + s * (length / 2 - thick)))
            for s in (-1, 1)
        ]
    else:
        bar = box((length, thick, thick), (cx, y, cz))
        posts = [
            box((thick, stand, thick), (cx + s * (length / 2 - thick), cy + out * stand / 2, cz))
            for s in (-1, 1)
        ]
    return merge(bar, *posts)


def knob(center, radius: float) -> trimesh.Trimesh:
    """A round knob sticking out of a front face (towards -y) at `center`."""
    depth = radius * 1.2
    turn = trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0))
    return trimesh.creation.cylinder(
        radius=radius, height=depth, transform=at(np.add(center, (0, -depth / 2, 0))) @ turn
    )


def at(xyz) -> np.ndarray:
    return trimesh.transformations.translation_matrix(xyz)


def hinged_door_panel(rng, w, h, t, side: int, handle: bool = True):
    """A door panel in its hinge frame: hinge line on z at x = 0, the panel spanning x in
    side·[0, w], its outer face at y = -t. Returns (mesh, axis) where rotating by +q opens it
    outwards (towards -y)."""
    panel = box((w, t, h), (side * w / 2, -t / 2, h / 2))
    parts = [panel]
    if handle:
        length = rng.uniform(0.15, 0.6) * h
        parts.append(
            bar_handle(rng, length, (side * w * rng.uniform(0.8, 0.92), -t, h * rng.uniform(0.45, 0.6)), True)
        )
    # side = +1: panel along +x from the hinge; rotating about -z swings +x towards -y.
    return merge(*parts), np.array([0.0, 0.0, -float(side)])


def part_joint(child: str, kind: str, parent: str, origin, axis, upper: float) -> Joint:
    """The joint moving link `child` from 0 to `upper` (named child_hinge or child_slide)."""
    return Joint(
        f"{child}_{'hinge' if kind == REVOLUTE else 'slide'}", kind, parent, child, origin, axis, 0.0, upper
    )


def one_hinge(category: str, parent, child, name: str, origin, axis, upper: float) -> ArticulatedObject:
    """An object of two links, (name, mesh) each, the child turning on one revolute joint from 0
    to `upper` rad about `axis` through `origin`."""
    joint = Joint(name, REVOLUTE, parent[0], child[0], origin, axis, 0.0, upper)
    return ArticulatedObject(category, [Link(*parent), Link(*child)], [joint], category)


def laptop(rng: np.random.Generator) -> ArticulatedObject:
    w, d = rng.uniform(0.28, 0.42), rng.uniform(0.19, 0.29)
    tb, tl = rng.uniform(0.012, 0.028), rng.uniform(0.005, 0.012)
    base = merge(
        box((w, d, tb), (0, 0, tb / 2)),
        box(
            (w * rng.uniform(0.75, 0.92), d * rng.uniform(0.35, 0.5), 0.002), (0, d * 0.15, tb + 0.001)
        ),  # keyboard
        box((w * 0.3, d * 0.22, 0.001), (0, -d * 0.3, tb + 0.0005)),  # trackpad
    )
    ld = d * rng.uniform(0.95, 1.02)
    lid = merge(
        box((w, ld, tl), (0, -ld / 2, tl / 2)), box((w * 0.9, ld * 0.85, 0.001), (0, -ld / 2, -0.0005))
    )
    upper = rng.uniform(1.8, 2.4)
    return one_hinge(
        "laptop", ("base", base), ("lid", lid), "lid_hinge", at((0, d / 2, tb)), (-1, 0, 0), upper
    )


def stapler(rng: np.random.Generator) -> ArticulatedObject:
    length, width = rng.uniform(0.12, 0.22), rng.uniform(0.03, 0.05)
    hb, ha = rng.uniform(0.008, 0.018), rng.uniform(0.02, 0.035)
    post_h = rng.uniform(0.01, 0.025)
    base = merge(
        box((length, width, hb), (length / 2, 0, hb / 2)),
        box((0.02, width * 0.8, post_h), (length - 0.01, 0, hb + post_h / 2)),  # hinge post
    )
    arm_len = length * rng.uniform(0.9, 1.0)
    arm = merge(
        box((arm_len, width * 0.9, ha), (-arm_len / 2, 0, ha / 2)),
        box((arm_len * 0.85, width * 0.6, ha * 0.4), (-arm_len * 0.5, 0, -ha * 0.2)),  # magazine
    )
    origin = at((length - 0.01, 0, hb + post_h))
    return one_hinge(
        "stapler", ("base", base), ("arm", arm), "arm_hinge", origin, (0, 1, 0), rng.uniform(0.5, 1.2)
    )


def door(rng: np.random.Generator) -> ArticulatedObject:
    w, h = rng.uniform(0.75, 1.1), rng.uniform(1.9, 2.3)
    post, depth, t = rng.uniform(0.05, 0.12), rng.uniform(0.1, 0.22), rng.uniform(0.03, 0.055)
    frame = merge(
        box((post, depth, h + post), (-w / 2 - post / 2, 0, (h + post) / 2)),
        box((post, depth, h + post), (w / 2 + post / 2, 0, (h + post) / 2)),
        box((w, depth, post), (0, 0, h + post / 2)),
    )
    side = int(rng.choice([-1, 1]))  # hinge on the left (+1: leaf spans +x) or right post
    leaf, axis = hinged_door_panel(rng, w - 0.01, h - 0.01, t, side, handle=False)
    hx, hz = w * rng.uniform(0.82, 0.92), h * rng.uniform(0.45, 0.52)
    knob = merge(
        bar_handle(rng, rng.uniform(0.1, 0.16), (side * hx, -t, hz), False),
        bar_handle(rng, rng.uniform(0.1, 0.16), (side * hx, 0.0, hz), False, out=1.0),
    )
    hinge_origin = at((-side * w / 2 + side * 0.005, t / 2, 0.005))
    upper = rng.uniform(1.4, 1.9)
    return one_hinge(
        "door", ("frame", frame), ("leaf", merge(leaf, knob)), "door_hinge", hinge_origin, axis, upper
    )


def scissors(rng: np.random.Generator) -> ArticulatedObject:
    blade, handle = rng.uniform(0.07, 0.13), rng.uniform(0.05, 0.08)
    bw, t = rng.uniform(0.01, 0.02), rng.uniform(0.002, 0.004)
    ring_r = rng.uniform(0.015, 0.03)

    def half(sign: int) -> trimesh.Trimesh:
        ring = trimesh.creation.annulus(r_min=ring_r * 0.6, r_max=ring_r, height=t * 1.5)
        ring.apply_translation((-handle - ring_r * 0.8, sign * ring_r * 0.9, 0))
        return merge(
            box((blade, bw, t), (blade / 2, sign * bw * 0.25, 0)),
            box((blade * 0.3, bw * 0.6, t), (blade * 0.95, sign * bw * 0.15, 0)),  # tapered tip
            box((handle, bw * 0.7, t * 1.2), (-handle / 2, sign * ring_r * 0.3, 0)),
            ring,
        )

    pivot = trimesh.creation.cylinder(radius=bw * 0.35, height=t * 3.2)
    lower = merge(half(1), pivot)
    lower.apply_translation((0, 0, t * 0.75))
    upper = half(-1)
    upper.apply_translation((0, 0, t * 0.75))
    origin, limit = at((0, 0, t * 1.5)), rng.uniform(0.5, 1.1)
    return one_hinge("scissors", ("lower", lower), ("upper", upper), "pivot", origin, (0, 0, 1), limit)


def oven(rng: np.random.Generator) -> ArticulatedObject:
    w, d, h = rng.uniform(0.5, 0.8), rng.uniform(0.5, 0.68), rng.uniform(0.55, 0.95)
    wall, t = rng.uniform(0.02, 0.04), rng.uniform(0.03, 0.05)
    panel_h = rng.uniform(0.08, 0.16)  # control panel above the door
    cavity_h = h - panel_h
    body = merge(
        open_box((w, d, cavity_h), (0, 0, cavity_h / 2), wall, "front"),
        box((w, d * 0.15, panel_h), (0, -d / 2 + d * 0.075, cavity_h + panel_h / 2)),
        box((w, d * 0.85, wall), (0, d * 0.075, h - wall / 2)),
        *[
            knob((x, -d / 2, cavity_h + panel_h / 2), rng.uniform(0.012, 0.025))
            for x in np.linspace(-w * 0.35, w * 0.35, int(rng.integers(2, 6)))
        ],
    )
    dh = cavity_h * rng.uniform(0.92, 0.99)
    door_mesh = merge(
        box((w * 0.98, t, dh), (0, -t / 2, dh / 2)),
        bar_handle(rng, w * rng.uniform(0.5, 0.85), (0, -t, dh * rng.uniform(0.85, 0.93)), False),
    )
    origin = at((0, -d / 2, (cavity_h - dh) / 2))
    return one_hinge(
        "oven", ("body", body), ("door", door_mesh), "door_hinge", origin, (1, 0, 0), rng.uniform(1.35, 1.6)
    )


def refrigerator(rng: np.random.Generator) -> ArticulatedObject:
    w, d, h = rng.uniform(0.55, 0.95), rng.uniform(0.6, 0.78), rng.uniform(1.4, 1.95)
    wall, t = rng.uniform(0.03, 0.06), rng.uniform(0.04, 0.08)
    shelves = [
        box((w - 2 * wall, d - 2 * wall, 0.01), (0, wall / 2, z))
        for z in np.sort(rng.uniform(0.2, 0.9, size=int(rng.integers(1, 4)))) * h
    ]
    body = merge(open_box((w, d, h), (0, 0, h / 2), wall, "front"), *shelves)
    links, joints = [Link("body", body)], []
    layout = rng.choice(["single", "side_by_side", "top_bottom"], p=[0.5, 0.25, 0.25])
    if layout == "single":
        side = int(rng.choice([-1, 1]))
        panels = [(side, w, h, -side * w / 2, 0.0)]
    elif layout == "side_by_side":
        split = rng.uniform(0.4, 0.6)
        panels = [(1, w * split, h, -w / 2, 0.0), (-1, w * (1 - split), h, w / 2, 0.0)]
    else:
        side = int(rng.choice([-1, 1]))
        split = rng.uniform(0.25, 0.4)
        panels = [
            (side, w, h * (1 - split), -side * w / 2, 0.0),
            (side, w, h * split, -side * w / 2, h * (1 - split)),
        ]
    for i, (side, pw, ph, hx, hz) in enumerate(panels):
        mesh, axis = hinged_door_panel(rng, pw - 0.006, ph - 0.006, t, side)
        name = f"door_{i}"
        links.append(Link(name, mesh))
        origin = at((hx + side * 0.003, -d / 2, hz + 0.003))
        joints.append(part_joint(name, REVOLUTE, "body", origin, axis, rng.uniform(1.55, 2.1)))
    return ArticulatedObject("refrigerator", links, joints, "refrigerator")


def microwave(rng: np.random.Generator) -> ArticulatedObject:
    w, d, h = rng.uniform(0.42, 0.62), rng.uniform(0.32, 0.46), rng.uniform(0.24, 0.36)
    wall, t = rng.uniform(0.01, 0.025), rng.uniform(0.02, 0.04)
    door_w = w * rng.uniform(0.68, 0.8)
    cavity_w = door_w
    body = merge(
        open_box((cavity_w, d, h), (-w / 2 + cavity_w / 2, 0, h / 2), wall, "front"),
        box((w - cavity_w, d, h), (w / 2 - (w - cavity_w) / 2, 0, h / 2)),  # control column
        *[
            box((0.03, 0.01, 0.012), (w / 2 - (w - cavity_w) / 2, -d / 2 - 0.005, z))
            for z in np.linspace(0.3, 0.8, int(rng.integers(2, 6))) * h
        ],
    )
    mesh, axis = hinged_door_panel(rng, door_w - 0.004, h - 0.004, t, 1, handle=bool(rng.random() < 0.6))
    origin = at((-w / 2 + 0.002, -d / 2, 0.002))
    return one_hinge(
        "microwave", ("body", body), ("door", mesh), "door_hinge", origin, axis, rng.uniform(1.55, 1.9)
    )


def table(rng: np.random.Generator) -> ArticulatedObject:
    w, d, h = rng.uniform(0.7, 1.5), rng.uniform(0.45, 0.8), rng.uniform(0.68, 0.8)
    top_t, leg = rng.uniform(0.02, 0.05), rng.uniform(0.035, 0.07)
    n = int(rng.integers(1, 4))
    box_h = rng.uniform(0.1, 0.2)  # drawer housing under the top
    wall = 0.015
    legs = [
        box((leg, leg, h - top_t), (sx * (w / 2 - leg / 2), sy * (d / 2 - leg / 2), (h - top_t) / 2))
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    housing_w = w - 2 * leg
    housing = open_box((housing_w, d - 2 * leg, box_h), (0, 0, h - top_t - box_h / 2), wall, "front")
    dividers = [
        box((wall, d - 2 * leg, box_h), (-housing_w / 2 + housing_w * k / n, 0, h - top_t - box_h / 2))
        for k in range(1, n)
    ]
    frame = merge(box((w, d, top_t), (0, 0, h - top_t / 2)), *legs, housing, *dividers)
    links, joints = [Link("table", frame)], []
    slot = housing_w / n
    dd = (d - 2 * leg) * rng.uniform(0.8, 0.95)
    for k in range(n):
        dw, dh = slot - 2 * wall - 0.006, box_h - 2 * wall - 0.006
        drawer = merge(
            open_box((dw, dd, dh), (0, dd / 2, dh / 2), 0.01, "top"),
            box((slot - 0.004, 0.018, box_h - 0.004), (0, -0.009, dh / 2)),  # front panel
            bar_handle(rng, dw * rng.uniform(0.3, 0.6), (0, -0.018, dh / 2), False),
        )
        cx = -housing_w / 2 + slot * (k + 0.5)
        name = f"drawer_{k}"
        links.append(Link(name, drawer))
        origin = at((cx, -(d - 2 * leg) / 2, h - top_t - box_h + wall + 0.003))
        joints.append(part_joint(name, PRISMATIC, "table", origin, (0, -1, 0), dd * rng.uniform(0.35, 0.5)))
    return ArticulatedObject("table", links, joints, "table")


def cabinet(rng: np.random.Generator) -> ArticulatedObject:
    """Storage furniture: one to three columns of compartments, each closed by a door or a drawer
    (two to nine parts, none under 0.12 m across). One part is then a small share of the object
    (about a tenth of its points, as on PartNet-Mobility's cabinets), which none of the paper's
    categories shows. Sample it with move="one": a robot opens one part at a time, the others
    stay where they are."""
    w, d, h = rng.uniform(0.45, 1.2), rng.uniform(0.35, 0.6), rng.uniform(0.45, 1.5)
    wall, t = rng.uniform(0.012, 0.03), rng.uniform(0.015, 0.03)
    plinth = rng.uniform(0.0, 0.1)
    body_h = h - plinth

    def edges(start: float, length: float, n: int) -> np.ndarray:  # n cells, none under 0.7 / 1.3 of another
        sizes = rng.uniform(0.7, 1.3, n)
        return start + length * np.concatenate([[0], np.cumsum(sizes) / sizes.sum()])

    n_cols = int(rng.integers(1, 1 + min(3, int(w / 0.3))))  # columns at least 0.19 m wide
    edges_x = edges(-w / 2, w, n_cols)
    frame = [open_box((w, d, body_h), (0, 0, plinth + body_h / 2), wall, "front")]
    if plinth > 0.01:
        frame.append(box((w - 0.04, d - 0.04, plinth), (0, 0.02, plinth / 2)))
    frame += [
        box((wall, d - wall, body_h - 2 * wall), (x, wall / 2, plinth + body_h / 2)) for x in edges_x[1:-1]
    ]
    links, joints = [], []
    for c in range(n_cols):
        x0, x1 = edges_x[c], edges_x[c + 1]
        least = 2 if n_cols == 1 else 1
        n_rows = int(rng.integers(least, 1 + max(least, min(3, int(body_h / 0.2)))))  # rows at least 0.12 m
        edges_z = edges(plinth, body_h, n_rows)
        frame += [box((x1 - x0 - wall, d - wall, wall), ((x0 + x1) / 2, wall / 2, z)) for z in edges_z[1:-1]]
        for r in range(n_rows):
            z0, z1 = edges_z[r], edges_z[r + 1]
            cw, ch = x1 - x0, z1 - z0
            name = f"part_{len(links)}"
            if ch < 0.4 and rng.random() < 0.6:
                dw, dh, dd = cw - 2 * wall - 0.006, ch - 2 * wall - 0.006, (d - wall) * rng.uniform(0.8, 0.95)
                mesh = merge(
                    open_box((dw, dd, dh), (0, dd / 2, dh / 2), 0.01, "top"),
                    box((cw - 0.004, 0.018, ch - 0.004), (0, -0.009, dh / 2)),  # front panel
                    bar_handle(
                        rng, dw * rng.uniform(0.3, 0.6), (0, -0.018, dh * rng.uniform(0.5, 0.8)), False
                    ),
                )
                origin = at(((x0 + x1) / 2, -d / 2, z0 + wall + 0.003))
                joints.append(
                    part_joint(name, PRISMATIC, "body", origin, (0, -1, 0), dd * rng.uniform(0.4, 0.8))
                )
            else:
                side = int(rng.choice([-1, 1]))
                mesh, axis = hinged_door_panel(rng, cw - 0.004, ch - 0.004, t, side)
                hx = x0 + 0.002 if side > 0 else x1 - 0.002
                joints.append(
                    part_joint(
                        name, REVOLUTE, "body", at((hx, -d / 2, z0 + 0.002)), axis, rng.uniform(1.3, 1.9)
                    )
                )
            links.append(Link(name, mesh))
    return ArticulatedObject("cabinet", [Link("body", merge(*frame))] + links, joints, "cabinet")


GENERATORS: dict[str, Callable[[np.random.Generator], ArticulatedObject]] = {
    "laptop": laptop,
    "stapler": stapler,
    "door": door,
    "scissors": scissors,
    "oven": oven,
    "refrigerator": refrigerator,
    "microwave": microwave,
    "table": table,
    "cabinet": cabinet,
}
ALL_CATEGORIES = tuple(GENERATORS)
CATEGORIES = ALL_CATEGORIES[:8]  # the paper's: the default datasets, experiments and reports


def make_object(category: str, seed: int) -> ArticulatedObject:
    """Instance `seed` of a category; the same (category, seed) always gives the same object."""
    if category not in GENERATORS:
        raise ValueError(f"unknown category '{category}'; choose from {', '.join(ALL_CATEGORIES)}")
    rng = np.random.default_rng([ALL_CATEGORIES.index(category), int(seed)])
    obj = GENERATORS[category](rng)
    obj.name = f"{category}_{seed:05d}"
    return obj
