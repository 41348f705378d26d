"""`make bench`: the library's benchmarks printed as tables (speed goals are checked here, never in
tests): data generation, the predictor's latency and memory, every method side by side, training
throughput. The node's own are in partmotion_ros.tools.bench."""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np
import torch

from partmotion_core.data.dataset import DatasetSpec, generate
from partmotion_core.data.observe import ObservationConfig
from partmotion_core.data.samples import SampleConfig
from partmotion_core.predictor import METHODS
from partmotion_core.report import markdown_table


def bench_data(samples: int = 1000, points: int = 2048) -> None:
    """Generating `samples` samples of 3 × points, full surface, all categories, all cores."""
    spec = DatasetSpec(
        objects_per_category=samples // 40,
        samples_per_object=5,
        seed=123,
        sample=SampleConfig(ObservationConfig(points=points)),
    )
    n = len(spec.categories) * spec.objects_per_category * spec.samples_per_object
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        generate(out, spec, progress=False)
        full = time.perf_counter() - t
        spec_partial = DatasetSpec(
            objects_per_category=2,
            samples_per_object=10,
            seed=123,
            sample=SampleConfig(ObservationConfig(points=points, partial=True)),
        )
        t = time.perf_counter()
        generate(out + "/p", spec_partial, progress=False)
        partial = (time.perf_counter() - t) / (len(spec.categories) * 20)
    markdown_table(
        "Data generation",
        [
            (f"{n} samples × 3 × {points} points, full surface (write included)", f"{full:.1f} s", "< 60 s"),
            ("partial single view, per sample", f"{partial * 1000:.0f} ms", "-"),
        ],
    )


def time_calls(p, c1: np.ndarray, q1: float, c2: np.ndarray, q2: float, n: int, poses: np.ndarray):
    """Seconds of n encodes of the pair (seed i for the i-th) and, after each, of a prediction
    of one pose (their midpoint) and of `poses` in one call: (encode, one, many) lists."""
    enc, one, many = [], [], []
    for i in range(n):
        t = time.perf_counter()
        state = p.encode(c1, q1, c2, q2, seed=i)
        enc.append(time.perf_counter() - t)
        t = time.perf_counter()
        p.predict(state, (q1 + q2) / 2)
        one.append(time.perf_counter() - t)
        t = time.perf_counter()
        p.predict(state, poses)
        many.append(time.perf_counter() - t)
    return enc, one, many


def _latency_child(checkpoint: str | None) -> None:
    """Runs in a fresh process so that its peak RSS is the model's alone; prints JSON."""
    from partmotion_core.fit.refine import RefineConfig
    from partmotion_core.predictor import DEFAULT_CHECKPOINT, load_predictor

    torch.set_num_threads(2)
    path = str(checkpoint or DEFAULT_CHECKPOINT)
    p = load_predictor("model", path)
    rng = np.random.default_rng(0)
    c1, c2 = rng.random((2048, 3)), rng.random((2048, 3))
    enc, one, many = time_calls(p, c1, 0.2, c2, 0.9, 23, np.linspace(0, 1, 16))
    warm = slice(3, None)  # the first calls pay for lazy initialisation
    refined = load_predictor("model", path, refine=RefineConfig())
    refine = []
    for i in range(6):
        t = time.perf_counter()
        refined.encode(c1, 0.2, c2, 0.9, seed=i)
        refine.append(time.perf_counter() - t)
    print(
        json.dumps(
            {
                "checkpoint": path,
                "encode": enc[warm],
                "one": one[warm],
                "many": many[warm],
                "refine": refine[1:],
                "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            }
        )
    )


def bench_model(checkpoint: str | None = None) -> None:
    cmd = [sys.executable, "-m", "partmotion_core.apps.bench", "--latency-child"] + (
        ["--checkpoint", checkpoint] if checkpoint else []
    )
    r = json.loads(
        subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
    )
    ms = lambda xs, q=50: f"{np.percentile(xs, q) * 1000:.1f} ms"
    markdown_table(
        "Predictor latency (default preset, 2048 points per frame, 2 threads)",
        [
            ("encode p50 / p95", f"{ms(r['encode'])} / {ms(r['encode'], 95)}", "p50 ≤ 100 ms"),
            ("predict, 1 pose, p50 / p95", f"{ms(r['one'])} / {ms(r['one'], 95)}", "p50 ≤ 15 ms"),
            ("predict, 16 poses in one call, p50 / p95", f"{ms(r['many'])} / {ms(r['many'], 95)}", "≤ 80 ms"),
            ("peak RSS of that process", f"{r['rss_mb']:.0f} MB", "≤ 1536 MB"),
            (
                "encode with refinement (RefineConfig(): 30 steps, 1024 points), p50",
                ms(r["refine"]),
                "opt-in",
            ),
        ],
    )


def bench_methods(repeats: int = 9) -> None:
    """Every method of load_predictor on the same door seen at two poses, in one run, so the
    default's cost is read beside the model's plain encode (the goal: within 2× of it)."""
    from partmotion_core.predictor import DEFAULT_METHOD, load_predictor

    torch.set_num_threads(2)
    c1, c2 = _door_pair()
    rows, p50 = [], {}
    for method in METHODS:
        p = load_predictor(method)
        n = repeats if method != "screw-fit" else 3  # seconds per encode
        # one call more: the first pays for lazy initialisation
        enc, one, many = time_calls(p, c1, 0.3, c2, 1.0, n + 1, np.linspace(0, 1.4, 16))
        p50[method] = np.median(enc[1:])
        ms = lambda xs, q=50: f"{np.percentile(xs[1:], q) * 1000:.0f}"
        goal = "p50 ≤ 2× model" if method == DEFAULT_METHOD else "-"
        rows.append((f"{method}: encode p50 / max", f"{ms(enc)} / {ms(enc, 100)} ms", goal))
        rows.append(
            (
                f"{method}: predict 1 pose / 16 poses, p50",
                f"{ms(one)} / {ms(many)} ms",
                "≤ 3 / 15 ms" if method == DEFAULT_METHOD else "-",
            )
        )
    rows.append(
        (f"{DEFAULT_METHOD} encode / model encode, p50", f"{p50[DEFAULT_METHOD] / p50['model']:.1f}×", "≤ 2×")
    )
    markdown_table("Every method on one door (2048 points per frame, 2 threads)", rows)


def bench_camera(repeats: int = 7) -> None:
    """The default's encode on the benchmarks' door with the camera still (no registration),
    free on the still pair (found still), and free with the second frame seen from a sensor moved
    by 15 cm and 10 degrees (registered); the goal: free at most 1.3× still."""
    from partmotion_core.fit.registration import CameraConfig
    from partmotion_core.predictor import DEFAULT_METHOD, load_predictor
    from partmotion_core.rigid import rotation_about

    torch.set_num_threads(2)
    c1, c2 = _door_pair()
    rot = rotation_about(np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0]), np.radians(10.0))
    moved = (c2 - 0.1 * np.array([1.0, -1.0, 0.5])) @ rot  # x1 = rot x2 + t
    still, free = load_predictor(DEFAULT_METHOD, camera=CameraConfig("still")), load_predictor(DEFAULT_METHOD)
    p50 = {}
    for name, p, second in (
        ("still", still, c2),
        ("free, still pair", free, c2),
        ("free, moved", free, moved),
    ):
        enc, _, _ = time_calls(p, c1, 0.3, second, 1.0, repeats + 1, np.linspace(0, 1.4, 2))
        p50[name] = float(np.median(enc[1:]))
    base = p50["still"]
    rows = [
        (
            f"camera {name}: encode p50",
            f"{ms * 1000:.0f} ms ({ms / base:.2f}× still)",
            "≤ 1.3× still" if name != "still" else "-",
        )
        for name, ms in p50.items()
    ]
    markdown_table(
        f"The camera free or still ({DEFAULT_METHOD}, one door, 2048 points per frame, 2 threads)", rows
    )


def bench_training(steps: int = 6, batch_size: int = 16) -> None:
    from partmotion_core.apps.train import MODEL_INPUTS, TrainConfig, training_loss
    from partmotion_core.model import PRESETS, PartMotionModel

    rows = []
    for name, use_grid in (("default", True), ("w/o NIR", False)):
        cfg = replace(PRESETS["default"], use_grid=use_grid)
        model = PartMotionModel(cfg)
        opt = torch.optim.AdamW(model.parameters(), 1e-3)
        n = cfg.points
        batch = {
            "points1": torch.rand(batch_size, n, 3) - 0.5,
            "points2": torch.rand(batch_size, n, 3) - 0.5,
            "target1": torch.rand(batch_size, n, 3) - 0.5,
            "labels1": torch.randint(-1, 1, (batch_size, n)),
            "pose1": torch.rand(batch_size, 3),
            "pose2": torch.rand(batch_size, 3),
            "pose3": torch.rand(batch_size, 3),
            "mask": torch.ones(batch_size, 3, dtype=torch.bool),
            "joint_type": torch.zeros(batch_size, 3, dtype=torch.long),
            "joint_axis": torch.nn.functional.normalize(torch.randn(batch_size, 3, 3), dim=-1),
            "joint_point": torch.zeros(batch_size, 3, 3),
            "joint_rate": torch.ones(batch_size, 3),
        }
        times = []
        for _ in range(steps):
            t = time.perf_counter()
            pred, screw = model(*(batch[k] for k in MODEL_INPUTS), return_screw=True)
            loss = training_loss(pred, screw, batch, TrainConfig())
            opt.zero_grad()
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - t)
        rows.append(
            (
                f"training, {name}, batch {batch_size} × {n} points",
                f"{batch_size / np.median(times[1:]):.1f} samples/s",
                "-",
            )
        )
    markdown_table("Training throughput (this machine, all threads)", rows)


def bench_joints(repeats: int = 3) -> None:
    """The fits' encode by the number of joints moving between the frames: the first J joints
    of one procedural cabinet of five parts moved, the rest held (the goal: J moving joints
    within J times one)."""
    from partmotion_core.data.observe import observe, random_placement
    from partmotion_core.data.procedural import make_object
    from partmotion_core.predictor import load_predictor

    torch.set_num_threads(2)
    obj = make_object("cabinet", 3)
    lim = obj.limits
    prismatic = [j.type == "prismatic" for j in obj.movable_joints]
    rng = np.random.default_rng(0)
    placement = random_placement(rng)
    rows = []
    for method in ("hybrid", "screw-fit"):
        p, one = load_predictor(method), None
        for moving in range(1, len(lim) + 1):
            q1 = lim[:, 0] + 0.1 * (lim[:, 1] - lim[:, 0])
            q2 = q1.copy()
            q2[:moving] = lim[:moving, 0] + 0.7 * (lim[:moving, 1] - lim[:moving, 0])
            c1, c2 = (
                observe(obj, q, placement, ObservationConfig(points=2048), rng).points for q in (q1, q2)
            )
            times = []
            for _ in range(repeats):
                t = time.perf_counter()
                p.encode(c1, q1[:moving], c2, q2[:moving], prismatic=prismatic[:moving])
                times.append(time.perf_counter() - t)
            p50 = float(np.median(times))
            one = p50 if moving == 1 else one
            rows.append(
                (
                    f"{method}: {moving} joint(s) moving, encode p50",
                    f"{p50 * 1000:.0f} ms ({p50 / one:.1f}× one)",
                    f"≤ {moving}× one",
                )
            )
    markdown_table(
        "Encode by joints moving (a cabinet of five parts, 2048 points per frame, 2 threads)", rows
    )


# the stages of the default encode a profile reports: (label, module path suffix, function)
STAGES = (
    ("network: encoder (PointNet++, cross-attention, grid U-Net)", "model.py", "encode"),
    ("network: query of I1's features", "model.py", "query"),
    ("the learned start judged (its motion against staying put)", "judge.py", "worse_than_staying"),
    ("fit: classical axis search (screw_fit)", "screw_fit.py", "fit_screws"),
    ("fit: the articulation fit in all", "articulation.py", "fit_articulation"),
    ("fit: EM labels", "joint_fit.py", "label"),
    ("fit: Gauss–Newton", "joint_fit.py", "gauss_newton"),
    ("fit: nearest-neighbour queries", "geometry.py", "nearest"),
    ("fit: clouds' trees and normals", "geometry.py", "__init__"),
    ("fit: which part moved by which joint (association)", "association.py", "associate"),
)


def _door_pair(points: int = 2048, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The benchmarks' door seen at 0.3 and 1.0 rad, full surface."""
    from partmotion_core.data.observe import observe, random_placement
    from partmotion_core.data.procedural import make_object

    obj = make_object("door", 1)
    rng = np.random.default_rng(seed)
    placement = random_placement(rng)
    c1, c2 = (observe(obj, [q], placement, ObservationConfig(points=points), rng).points for q in (0.3, 1.0))
    return c1, c2


def bench_profile(repeats: int = 6) -> None:
    """Where the default's encode spends its time: cumulative seconds per stage over `repeats`
    encodes of the door pair (cProfile; stages nest, so they do not add up), a joint's starts
    fitted one after the other rather than side by side."""
    import cProfile
    import pstats

    from partmotion_core.fit import joint_fit
    from partmotion_core.predictor import DEFAULT_METHOD, load_predictor

    class OneAfterAnother:  # the profiler sees the main thread only: the starts are fitted in it
        map = staticmethod(map)

    torch.set_num_threads(2)
    c1, c2 = _door_pair()
    p = load_predictor(DEFAULT_METHOD)
    p.encode(c1, 0.3, c2, 1.0)  # lazy initialisation
    prof = cProfile.Profile()
    pool, joint_fit._STARTS = joint_fit._STARTS, OneAfterAnother()
    try:
        t = time.perf_counter()
        prof.enable()
        for i in range(repeats):
            p.encode(c1, 0.3, c2, 1.0, seed=i)
        prof.disable()
        total = (time.perf_counter() - t) / repeats
    finally:
        joint_fit._STARTS = pool
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (calls, primitive, tottime, cumtime, callers)
    rows = [(f"{DEFAULT_METHOD} encode in all, per pair", f"{total * 1000:.0f} ms", "100 %")]
    for label, path, name in STAGES:
        hits = [(v[1], v[3]) for (f, _, n), v in stats.items() if n == name and f.endswith(path)]
        calls, cum = sum(h[0] for h in hits), sum(h[1] for h in hits)
        rows.append(
            (
                f"{label} ({calls / repeats:.0f} calls)",
                f"{cum / repeats * 1000:.0f} ms",
                f"{cum / repeats / total:.0%}",
            )
        )
    markdown_table(
        f"Where the {DEFAULT_METHOD} encode's time goes (door, 2048 points per frame, 2 threads, profiled)",
        rows,
    )


def bench_scaling(sizes: tuple[int, ...] = (1024, 2048, 4096, 8192, 16384), repeats: int = 3) -> None:
    """Encode time of every method by the points per frame (the fit works on at most FIT_POINTS
    of them and the network on its own count; the rest is labelling and querying every point)."""
    from partmotion_core.predictor import load_predictor

    torch.set_num_threads(2)
    rows = []
    for method in METHODS:
        p = load_predictor(method)
        base = None
        for n in sizes:
            c1, c2 = _door_pair(n)
            p.encode(c1, 0.3, c2, 1.0)
            times = []
            for i in range(repeats):
                t = time.perf_counter()
                p.encode(c1, 0.3, c2, 1.0, seed=i)
                times.append(time.perf_counter() - t)
            p50 = float(np.median(times))
            base = base or p50
            rows.append(
                (
                    f"{method}: {n} points per frame, encode p50",
                    f"{p50 * 1000:.0f} ms ({p50 / base:.1f}× at {sizes[0]})",
                    "≤ n log n",
                )
            )
    markdown_table("Encode by resolution (the door pair, 2 threads)", rows)


def bench_nearest(
    points: int = 2048, queries: tuple[int, ...] = (400, 2048, 4096), repeats: int = 50
) -> None:
    """The fit's inner query, each point's nearest neighbour in a cloud, as the fit makes it (a
    kd-tree, one or two threads) beside a batched brute force in torch (all distances, then the
    least), on the CPU and, where there is one, a GPU: the question whether the fit's work is
    better done as batched tensor operations on a device."""
    from scipy.spatial import cKDTree

    torch.set_num_threads(2)
    rng = np.random.default_rng(0)
    cloud, _ = _door_pair(points)
    tree = cKDTree(cloud)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    rows = []
    for n in queries:
        x = cloud[rng.integers(0, len(cloud), n)] + rng.normal(0, 0.005, (n, 3))
        for workers in (1, 2):
            t = time.perf_counter()
            for _ in range(repeats):
                tree.query(x, workers=workers)
            rows.append(
                (
                    f"{n} queries: kd-tree, {workers} thread(s)",
                    f"{(time.perf_counter() - t) / repeats * 1e3:.2f} ms",
                    "-",
                )
            )
        for device in devices:
            a, b = torch.from_numpy(x).to(device), torch.from_numpy(cloud).to(device)
            torch.cdist(a, b).min(1)  # warm-up (a GPU's first call compiles its kernels)
            t = time.perf_counter()
            for _ in range(repeats):
                torch.cdist(a, b).min(1)
            if device == "cuda":
                torch.cuda.synchronize()
            rows.append(
                (
                    f"{n} queries: torch brute force, float64, {device}",
                    f"{(time.perf_counter() - t) / repeats * 1e3:.2f} ms",
                    "-",
                )
            )
    markdown_table(f"Nearest neighbours in a {points}-point door cloud (the fit's inner query)", rows)


# every table `make bench` prints, by the name --only takes
BENCHES = {
    "data": bench_data,
    "model": bench_model,
    "methods": bench_methods,
    "camera": bench_camera,
    "profile": bench_profile,
    "nearest": bench_nearest,
    "scaling": bench_scaling,
    "joints": bench_joints,
    "training": bench_training,
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-bench", description=__doc__)
    p.add_argument("--only", choices=list(BENCHES), nargs="*", default=None)
    p.add_argument(
        "--checkpoint", default=None, help="checkpoint for the latency table (default: the shipped one)"
    )
    p.add_argument("--latency-child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.latency_child:
        _latency_child(args.checkpoint)
        return 0
    for name, bench in BENCHES.items():
        if name not in (args.only or BENCHES):
            continue
        if name == "model":
            bench_model(args.checkpoint)
        else:
            bench()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
