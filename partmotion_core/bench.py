"""`make bench`: benchmarks printed as tables (speed goals are checked here, never in tests)."""
from __future__ import annotations

import argparse
import tempfile
import time

from .data.dataset import DatasetSpec, generate
from .data.observe import ObservationConfig
from .data.samples import SampleConfig


def table(title: str, rows: list[tuple[str, str, str]]) -> None:
    print(f"\n## {title}\n")
    print("| measure | value | goal |\n| --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")


def bench_data(samples: int = 1000, points: int = 2048) -> None:
    """Generating `samples` samples of 3 × points, full surface, all categories, all cores."""
    spec = DatasetSpec(objects_per_category=samples // 40, samples_per_object=5, seed=123,
                       sample=SampleConfig(ObservationConfig(points=points)))
    n = len(spec.categories) * spec.objects_per_category * spec.samples_per_object
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        generate(out, spec, progress=False)
        full = time.perf_counter() - t
        spec_partial = DatasetSpec(objects_per_category=2, samples_per_object=10, seed=123,
                                   sample=SampleConfig(ObservationConfig(points=points, partial=True)))
        t = time.perf_counter()
        generate(out + "/p", spec_partial, progress=False)
        partial = (time.perf_counter() - t) / (len(spec.categories) * 20)
    table("Data generation", [
        (f"{n} samples × 3 × {points} points, full surface (write included)", f"{full:.1f} s", "< 60 s"),
        (f"partial single view, per sample", f"{partial * 1000:.0f} ms", "-"),
    ])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-bench", description=__doc__)
    p.add_argument("--only", choices=["data"], nargs="*", default=None)
    args = p.parse_args(argv)
    only = set(args.only or ["data"])
    if "data" in only:
        bench_data()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
