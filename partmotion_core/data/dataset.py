"""Datasets on disk: sharded .npz files of stacked samples plus a manifest.json.

Splits are by object instance (train / val / test never share an object); held-out categories
go to test whole. Joint vectors are padded to the dataset's largest joint count J with
`joint_mask` marking real joints, so one array holds single- and multi-part objects.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from partmotion_core.data.articulated import ArticulatedObject
from partmotion_core.data.procedural import ALL_CATEGORIES, CATEGORIES, make_object
from partmotion_core.data.samples import Sample, SampleConfig, make_sample
from partmotion_core.data.urdf import load_urdf

SPLITS = ("train", "val", "test")
FORMAT_VERSION = 1
# Per-joint arrays padded along their first axis (after the sample axis) to the dataset's J.
_JOINT_FIELDS = {
    "pose1": 0.0,
    "pose2": 0.0,
    "pose3": 0.0,
    "joint_type": -1,
    "joint_axis": 0.0,
    "joint_point": 0.0,
    "joint_limits": 0.0,
    "joint_rate": 1.0,
}


@dataclass
class DatasetSpec:
    categories: list[str] = field(default_factory=lambda: list(CATEGORIES))
    objects_per_category: int = 20
    samples_per_object: int = 10
    seed: int = 0
    sample: SampleConfig = SampleConfig()
    holdout_categories: list[str] = field(default_factory=list)
    fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    urdf: list[str] = field(default_factory=list)
    urdf_split: str = "test"
    urdf_scale: float = 1.0
    shard_size: int = 512

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sample"] = self.sample.to_dict()
        return d

    @staticmethod
    def from_dict(d: dict) -> DatasetSpec:
        d = dict(d)
        d["sample"] = SampleConfig.from_dict(d["sample"])
        d["fractions"] = tuple(d["fractions"])
        return DatasetSpec(**d)


@dataclass(frozen=True)
class ObjectEntry:
    source: str  # a procedural category name, or "urdf"
    ref: str  # object seed for procedural objects, URDF path otherwise
    split: str

    def build(self, urdf_scale: float = 1.0) -> ArticulatedObject:
        if self.source == "urdf":
            return load_urdf(self.ref, scale=urdf_scale)
        return make_object(self.source, int(self.ref))


def split_objects(spec: DatasetSpec) -> list[ObjectEntry]:
    """Every object of the dataset with its split, decided per object from the seed."""
    unknown = sorted(set(spec.categories + spec.holdout_categories) - set(ALL_CATEGORIES))
    if unknown:
        raise ValueError(f"unknown categories {unknown}; choose from {', '.join(ALL_CATEGORIES)}")
    if spec.urdf_split not in SPLITS:
        raise ValueError(f"urdf split must be one of {SPLITS}")
    entries = []
    for category in spec.categories + [c for c in spec.holdout_categories if c not in spec.categories]:
        n = spec.objects_per_category
        seeds = spec.seed * 100_000 + np.arange(n)
        if category in spec.holdout_categories:
            entries += [ObjectEntry(category, str(s), "test") for s in seeds]
            continue
        order = np.random.default_rng([spec.seed, ALL_CATEGORIES.index(category)]).permutation(n)
        _, val_share, test_share = spec.fractions
        n_val = int(round(val_share * n)) if n >= 3 else 0
        n_test = int(round(test_share * n)) if n >= 3 else 0
        n_val, n_test = max(n_val, int(n >= 3)), max(n_test, int(n >= 3))
        split_of = np.array(["train"] * n, dtype=object)
        split_of[order[:n_val]] = "val"
        split_of[order[n_val : n_val + n_test]] = "test"
        entries += [ObjectEntry(category, str(s), str(split_of[i])) for i, s in enumerate(seeds)]
    entries += [ObjectEntry("urdf", str(Path(p)), spec.urdf_split) for p in spec.urdf]
    return entries


def _object_samples(args: tuple[ObjectEntry, DatasetSpec, int]) -> list[Sample]:
    entry, spec, index = args
    obj = entry.build(spec.urdf_scale)
    if not obj.movable_joints:
        raise ValueError(f"object {entry.ref} has no movable joint")
    rng = np.random.default_rng([spec.seed, 7, index])
    return [make_sample(obj, spec.sample, rng) for _ in range(spec.samples_per_object)]


def stack(samples: list[Sample], n_joints: int) -> dict[str, np.ndarray]:
    """Samples stacked into arrays, joint fields padded to n_joints, plus joint_mask."""
    out: dict[str, np.ndarray] = {}
    arrays = [s.arrays() for s in samples]
    for key in arrays[0]:
        values = [a[key] for a in arrays]
        if key in _JOINT_FIELDS:
            pad = _JOINT_FIELDS[key]
            values = [
                np.concatenate([v, np.full((n_joints - len(v),) + v.shape[1:], pad, v.dtype)]) for v in values
            ]
        out[key] = np.stack(values)
    out["joint_mask"] = np.stack([np.arange(n_joints) < len(s.pose1) for s in samples])
    return out


def generate(out: str | Path, spec: DatasetSpec, workers: int | None = None, progress: bool = True) -> dict:
    """Generate a dataset into `out`; returns the manifest (also written as manifest.json)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    entries = split_objects(spec)
    if not entries:
        raise ValueError("the dataset spec selects no objects")
    workers = workers or min(os.cpu_count() or 1, 8)
    jobs = [(e, spec, i) for i, e in enumerate(entries)]
    by_split: dict[str, list[Sample]] = {s: [] for s in SPLITS}
    bar = tqdm(total=len(jobs) * spec.samples_per_object, desc="samples", unit="sample", disable=not progress)
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            results = pool.map(_object_samples, jobs, chunksize=max(1, len(jobs) // (8 * workers)))
            for entry, samples in zip(entries, results):
                by_split[entry.split] += samples
                bar.update(len(samples))
    else:
        for entry, job in zip(entries, jobs):
            samples = _object_samples(job)
            by_split[entry.split] += samples
            bar.update(len(samples))
    bar.close()

    n_joints = max(len(s.pose1) for samples in by_split.values() for s in samples)
    shards: dict[str, list[str]] = {}
    for split, samples in by_split.items():
        shards[split] = []
        for k in range(0, len(samples), spec.shard_size):
            name = f"{split}-{k // spec.shard_size:04d}.npz"
            np.savez(out / name, **stack(samples[k : k + spec.shard_size], n_joints))
            shards[split].append(name)
    manifest = {
        "format_version": FORMAT_VERSION,
        "spec": spec.to_dict(),
        "n_joints": n_joints,
        "points": spec.sample.observation.points,
        "categories": sorted({s.category for samples in by_split.values() for s in samples}),
        "splits": {
            s: {
                "samples": len(by_split[s]),
                "shards": shards[s],
                "objects": [f"{e.source}:{e.ref}" for e in entries if e.split == s],
            }
            for s in SPLITS
        },
    }
    text = json.dumps(manifest, indent=2)
    (out / "manifest.json").write_text(text)
    return json.loads(text)  # exactly what read_manifest gives (tuples become lists)


def read_manifest(root: str | Path) -> dict:
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{root} is not a PartMotion dataset (no manifest.json)")
    return json.loads(path.read_text())


def load_split(root: str | Path, split: str) -> dict[str, np.ndarray]:
    """All samples of one split as stacked arrays (keys as in Sample, plus joint_mask)."""
    manifest = read_manifest(root)
    if split not in manifest["splits"]:
        raise ValueError(f"dataset {root} has no split '{split}'")
    parts = [dict(np.load(Path(root) / name)) for name in manifest["splits"][split]["shards"]]
    if not parts:
        return {}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def read_manifests(roots: Sequence[str | Path]) -> dict:
    """Several datasets read as one: the union of their categories, the largest joint count, the
    first spec as "spec" and all of them as "specs"."""
    manifests = [read_manifest(r) for r in roots]
    points = sorted({m["points"] for m in manifests})
    if len(points) > 1:
        raise ValueError(f"the datasets have different point counts ({points}); generate them alike")
    units = sorted({m["spec"]["sample"].get("pose_units", "joint") for m in manifests})
    if len(units) > 1:  # φ would mean two things in one model
        raise ValueError(f"the datasets have different pose units ({', '.join(units)}); generate them alike")
    return {
        "spec": manifests[0]["spec"],
        "specs": [m["spec"] for m in manifests],
        "points": points[0],
        "n_joints": max(m["n_joints"] for m in manifests),
        "categories": sorted({c for m in manifests for c in m["categories"]}),
    }


def pad_joints(data: dict[str, np.ndarray], n_joints: int) -> dict[str, np.ndarray]:
    """Stacked samples with their per-joint arrays padded along the joint axis to n_joints, with
    the fills `stack` uses (joint_mask False). A dataset from before pose units has no joint_rate:
    φ is then in joint units, one per unit of φ."""
    data = {"joint_rate": np.ones(data["pose1"].shape, np.float32), **data}

    def pad(key: str, x: np.ndarray) -> np.ndarray:
        fill = False if key == "joint_mask" else _JOINT_FIELDS.get(key)
        if fill is None or x.shape[1] == n_joints:
            return x
        return np.pad(x, [(0, 0), (0, n_joints - x.shape[1])] + [(0, 0)] * (x.ndim - 2), constant_values=fill)

    return {k: pad(k, v) for k, v in data.items()}


def load_splits(roots: Sequence[str | Path], split: str) -> dict[str, np.ndarray]:
    """One split of several datasets, concatenated, joint fields padded to the largest J (a
    dataset of one-joint cabinets beside one of three-drawer tables)."""
    parts = [d for d in (load_split(r, split) for r in roots) if d]
    if not parts:
        return {}
    n_joints = max(d["pose1"].shape[1] for d in parts)
    parts = [pad_joints(d, n_joints) for d in parts]
    keys = [k for k in parts[0] if all(k in d for d in parts[1:])]
    return {k: np.concatenate([d[k] for d in parts]) for k in keys}
