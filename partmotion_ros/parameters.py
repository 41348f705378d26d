"""The node's parameters as one table: name, type, default, range, read-only, description.

`Settings` is the table (each field one parameter, its metadata the descriptor) and, frozen, the
snapshot of the values the node works with: the node declares its parameters from it, checks a
change against it, swaps in the new snapshot in one assignment, and the README's parameter table
is `markdown_table()` (a test compares them). `python -m partmotion_ros.parameters` prints it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

from partmotion_core.fit.registration import CAMERA_MODES, FREE_CAMERA, ROTATION_RANGE, TRANSLATION_RANGE
from partmotion_core.predictor import DEFAULT_METHOD, JOINT_BOUND, MAX_JOINTS, MAX_POSE_SIGMA, METHODS
from partmotion_ros.intake import (
    MAX_EXTRAPOLATION,
    MAX_JOINT_POSITION,
    MAX_POINTS,
    MAX_RANGE,
    MAX_RESPONSE_POINTS,
    MIN_POSE_DELTA,
    SYNC_TOLERANCE,
)

DEVICES = ("cpu", "cuda", "auto")
VIEWPOINTS = ("sensor", "unknown")


def _param(default, description: str, limits=None, choices=(), read_only: bool = False):
    """A field of Settings. limits: (lowest, highest) for a number; choices: the strings it takes;
    read_only: read when the node loads its method (at start-up, or at configure when managed)."""
    meta = {"description": description, "limits": limits, "choices": choices, "read_only": read_only}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Settings:
    """Every parameter of partmotion_node with its value. Lists are tuples here (frozen); a list
    of one empty string is ROS's empty list (a parameter's type comes from its default)."""

    method: str = _param(
        DEFAULT_METHOD,
        "hybrid: the learned model's screws finished by the articulation fit; screw-fit: the classical "
        "axis search finished by the same fit (no learning); model: the learned model alone",
        choices=METHODS,
        read_only=True,
    )
    model_path: str = _param(
        "",
        "checkpoint to load; empty: the shipped model (checkpoints/clutter.pt: for cluttered scenes)",
        read_only=True,
    )
    device: str = _param("cpu", "where the model runs", choices=DEVICES, read_only=True)
    refine_steps: int = _param(
        0,
        "method model only: fit a copy of the decoder to each pair's second frame in this many steps "
        "(30 cost about four encodes); 0: off",
        limits=(0, 10_000),
        read_only=True,
    )
    fit_time_budget: float = _param(
        10.0,
        "seconds the articulation fit may take per pair (hybrid, screw-fit); past it the fit stops "
        "with the best motion so far and the status says so",
        limits=(0.1, 600.0),
        read_only=True,
    )
    pose_sigma: float = _param(
        0.0,
        "noise of the joint positions read (standard deviation, rad or m; the fits): above 0 each "
        "joint's motion between the frames follows the frames, pulled towards the readings by this "
        "noise; 0: the readings are exact",
        limits=(0.0, MAX_POSE_SIGMA),
        read_only=True,
    )
    joint_names: tuple[str, ...] = _param(
        ("",), "joints that make up the part pose; empty: all joints of the first JointState", read_only=True
    )
    cloud_topic: str = _param("points", "PointCloud2 input topic", read_only=True)
    joint_state_topic: str = _param("joint_states", "JointState input topic", read_only=True)
    prismatic_joints: tuple[str, ...] = _param(("",), "joints measured in metres (the others in radians)")
    revolute_joints: tuple[str, ...] = _param(
        ("",), "joints measured in radians; with infer_joint_types, the joints in neither list are found"
    )
    infer_joint_types: bool = _param(
        False,
        "the fits (hybrid, screw-fit) find the type of a joint in neither prismatic_joints nor "
        "revolute_joints (fitted both ways, the evidence picks); false: such joints are revolute",
    )
    max_joints: int = _param(
        MAX_JOINTS,
        "most joints that may move between the two frames of a pair (the fits; the model takes 3); "
        "a pair with more is refused",
        limits=JOINT_BOUND,
        read_only=True,
    )
    num_points: int = _param(
        0, "points per predicted cloud (a subset of the first frame); 0: all of them", limits=(0, 10_000_000)
    )
    min_pose_delta: float = _param(
        MIN_POSE_DELTA,
        "least joint change (joint units) between the two frames of a pair",
        limits=(1e-6, 1e3),
    )
    sync_tolerance: float = _param(
        SYNC_TOLERANCE, "largest time gap (s) between a cloud and its joint state", limits=(0.0, 10.0)
    )
    publish_predictions: bool = _param(True, "publish the latest prediction on ~/predicted_points")
    viewpoint: str = _param(
        "sensor",
        "where each cloud was seen from (the fits): sensor: the cloud frame's origin is the depth "
        "sensor (a camera's frame), so what one frame's sensor could not see is unknown to the fit, "
        "not moved; unknown: every surface is taken as seen (whole clouds, clouds merged from several "
        "sensors, or moved to another frame)",
        choices=VIEWPOINTS,
    )
    camera: str = _param(
        FREE_CAMERA.mode,
        "auto: the camera may move between the two frames of a pair (a turning head, a backing base): "
        "the static body is registered and the joints are found relative to it, in the first cloud's "
        "frame; still: the two clouds are taken as one sensor frame",
        choices=CAMERA_MODES,
        read_only=True,
    )
    max_camera_translation: float = _param(
        FREE_CAMERA.max_translation,
        "camera auto: a pair whose sensor moved farther than this (m) between its frames is refused",
        limits=TRANSLATION_RANGE,
        read_only=True,
    )
    max_camera_rotation: float = _param(
        FREE_CAMERA.max_rotation,
        "camera auto: a pair whose sensor turned by more than this (degrees) between its frames is refused",
        limits=ROTATION_RANGE,
        read_only=True,
    )
    target_frame: str = _param(
        "",
        "if set, clouds in any other frame are dropped (no tf lookup: the node works in the cloud's frame)",
    )
    crop_min: tuple[float, ...] = _param(
        (0.0,), "crop box lower corner x, y, z in the cloud frame; one value: no crop"
    )
    crop_max: tuple[float, ...] = _param(
        (0.0,), "crop box upper corner x, y, z in the cloud frame; one value: no crop"
    )
    max_extrapolation: float = _param(
        MAX_EXTRAPOLATION,
        "targets farther outside the pair's poses than this many times |φ2 - φ1| are refused",
        limits=(0.0, 100.0),
    )
    max_queries: int = _param(64, "most target poses one ~/predict request may ask for", limits=(1, 10_000))
    max_response_points: int = _param(
        MAX_RESPONSE_POINTS,
        "most points one ~/predict answer may hold (queries x points per cloud)",
        limits=(1_000, 100_000_000),
    )
    max_points: int = _param(
        MAX_POINTS,
        "points per input cloud; larger clouds are thinned evenly to this many (bounds the work per pair)",
        limits=(64, 10_000_000),
    )
    max_range: float = _param(
        MAX_RANGE, "points farther than this from the sensor (m) are dropped and counted", limits=(0.01, 1e4)
    )
    max_joint_position: float = _param(
        MAX_JOINT_POSITION,
        "joint states with a position beyond ± this (rad or m) are refused",
        limits=(1e-3, MAX_JOINT_POSITION),
    )

    @classmethod
    def of(cls, values: dict[str, Any], check: bool = True) -> Settings:
        """Settings from parameter values (arrays as ROS gives them); check: ValueError, one
        sentence, for values that cannot work together."""
        settings = cls(**{k: _frozen(v) for k, v in values.items()})
        if check:
            settings.check()
        return settings

    def changed(self, values: dict[str, Any], loaded: bool) -> Settings:
        """These settings with some values changed; ValueError (one sentence) for a change that
        cannot work, or, loaded: of a read-only parameter (read when the method was loaded)."""
        if loaded:
            fixed = [n for n, v in values.items() if READ_ONLY[n] and _frozen(v) != getattr(self, n)]
            if fixed:
                raise ValueError(f"{fixed[0]} is read when the method loads: clean the node up to change it")
        return Settings.of({**{f.name: getattr(self, f.name) for f in fields(self)}, **values})

    def check(self) -> None:
        """ValueError (one sentence) for values that cannot work together."""
        for f in fields(self):
            choices = f.metadata["choices"]
            if choices and getattr(self, f.name) not in choices:
                raise ValueError(
                    f"{f.name} must be one of {', '.join(choices)}, got '{getattr(self, f.name)}'"
                )
        if self.refine_steps and self.method != "model":
            raise ValueError("refine_steps is for method 'model' only")
        if self.infer_joint_types and self.method == "model":
            raise ValueError(
                "infer_joint_types is for the fits (hybrid, screw-fit): the model needs every type"
            )
        both = set(self.names("prismatic_joints")) & set(self.names("revolute_joints"))
        if both:
            raise ValueError(f"joint {sorted(both)[0]} is in both prismatic_joints and revolute_joints")
        self.crop()

    def crop(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The crop box, None for no crop; ValueError (one sentence) for a box that would drop
        everything or nothing by accident."""
        for name, v in (("crop_min", self.crop_min), ("crop_max", self.crop_max)):
            if len(v) not in (1, 3):
                raise ValueError(f"{name} takes x, y, z (or one value for no crop)")
        if len(self.crop_min) != 3 or len(self.crop_max) != 3:
            return None
        lo, hi = np.asarray(self.crop_min, float), np.asarray(self.crop_max, float)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise ValueError("crop_min and crop_max must be finite")
        if (lo >= hi).any():
            raise ValueError(f"crop_min {lo.tolist()} must lie below crop_max {hi.tolist()} on every axis")
        return lo, hi

    @property
    def sensor(self) -> np.ndarray | None:
        """Each frame's sensor position in its cloud's frame, as the fits take it (None: unknown)."""
        return np.zeros(3) if self.viewpoint == "sensor" else None

    def types(self, joints: Sequence[str]) -> list[bool | None]:
        """Per joint: True (prismatic), False (revolute) or None (to be found: infer_joint_types)."""
        prismatic, revolute = set(self.names("prismatic_joints")), set(self.names("revolute_joints"))
        unlisted = None if self.infer_joint_types else False
        return [True if n in prismatic else False if n in revolute else unlisted for n in joints]

    def names(self, which: str) -> list[str]:
        """joint_names, prismatic_joints or revolute_joints without ROS's empty-list placeholder."""
        return [n for n in getattr(self, which) if n]


READ_ONLY = {f.name: f.metadata["read_only"] for f in fields(Settings)}


def _frozen(value):
    """A parameter's value as Settings holds it (arrays, lists and array.array alike, as tuples)."""
    return value if isinstance(value, str) or not isinstance(value, Sequence) else tuple(value)


def _ros(value):
    """A value as a ROS parameter holds it (lists, not tuples)."""
    return list(value) if isinstance(value, tuple) else value


def descriptor(name: str, enforce_read_only: bool) -> ParameterDescriptor:
    """The parameter's descriptor. enforce_read_only: rclpy refuses any change of a read-only
    parameter (the plain node reads them once); a managed node refuses them itself while loaded."""
    f = {f.name: f for f in fields(Settings)}[name]
    meta = f.metadata
    additional = f"one of {', '.join(meta['choices'])}" if meta["choices"] else ""
    desc = ParameterDescriptor(
        description=meta["description"],
        additional_constraints=additional,
        read_only=meta["read_only"] and enforce_read_only,
    )
    if meta["limits"] and isinstance(f.default, float):
        lo, hi = meta["limits"]
        desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi))]
    elif meta["limits"]:
        lo, hi = meta["limits"]
        desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi))]
    if isinstance(f.default, tuple):
        desc.type = (
            ParameterType.PARAMETER_STRING_ARRAY
            if isinstance(f.default[0], str)
            else ParameterType.PARAMETER_DOUBLE_ARRAY
        )
    return desc


def declarations(enforce_read_only: bool) -> list[tuple[str, Any, ParameterDescriptor]]:
    """(name, default, descriptor) of every parameter, for Node.declare_parameters."""
    return [(f.name, _ros(f.default), descriptor(f.name, enforce_read_only)) for f in fields(Settings)]


def _cell(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    return f"{value:,}" if isinstance(value, int) else repr(value)


def _escaped(text: str) -> str:
    """Text for a markdown table cell, where | ends the cell."""
    return text.replace("|", r"\|")


def _type(f) -> str:
    if isinstance(f.default, tuple):
        return "string[]" if isinstance(f.default[0], str) else "double[]"
    return {bool: "bool", int: "int", float: "double", str: "string"}[type(f.default)]


def markdown_table() -> str:
    """The README's parameter table."""
    rows = [
        "| name | type | default | range | read-only | description |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for f in fields(Settings):
        meta = f.metadata
        if meta["choices"]:
            span = ", ".join(meta["choices"])
        elif meta["limits"]:
            span = f"{_cell(meta['limits'][0])} to {_cell(meta['limits'][1])}"
        else:
            span = ""
        read_only = "yes" if meta["read_only"] else ""
        rows.append(
            f"| `{f.name}` | {_type(f)} | `{_cell(f.default)}` | {span} | {read_only} "
            f"| {_escaped(meta['description'])} |"
        )
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
