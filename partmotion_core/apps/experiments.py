"""partmotion-experiments: the paper's experiments on our data, beside a classical baseline.

  partmotion-experiments --out DIR [--quick] [--checkpoint CKPT --ablation CKPT] [--jobs N]

Every table runs under the observation conditions of CONDITIONS: clean full surfaces; a partial
single view (a different camera per frame); a fixed camera, with fixed or range-dependent depth
noise and flying pixels; noise (Gaussian σ = 0.5% of the extent plus 2% outliers); clutter around
the object; φ as a fraction of the joint range, which takes the angle away from the classical
baseline; and the robot's camera moved between the frames (the methods register the static body;
its model is fine-tuned on moved pairs as seen).
The clean-condition models are the given checkpoints (the shipped ones by default); for every other
condition they are fine-tuned on that condition's data. Tables (EPE beside the paper's metric):
  1 unseen objects of the training categories       4 interpolation and extrapolation of φ
  2 few-shot transfer to a new category              5 multi-part objects (φ a 2-vector)
  3 CD and PAE summary                               6 real PartNet-Mobility objects, zero-shot
Writes DIR/report.md, DIR/report.json and the figures beside them.
Run again with the same DIR, a stopped run resumes: its data, finished trainings and finished
evaluations (DIR/evaluations/) are kept.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from partmotion_core.data.clutter import CLUTTER_KINDS
from partmotion_core.data.dataset import DatasetSpec, generate, load_split
from partmotion_core.data.observe import RANGE_NOISE, ObservationConfig
from partmotion_core.data.procedural import CATEGORIES
from partmotion_core.data.samples import SampleConfig

CONDITIONS = {
    "clean": {},
    "partial": {"partial": True},
    "fixed_camera": {"partial": True, "fixed_camera": True, "depth_noise": 0.002},
    "noise": {"noise": 0.005, "outliers": 0.02},
    "fraction": {"pose_units": "fraction"},
    "robot_camera": {
        "partial": True,
        "fixed_camera": True,
        "depth_noise": RANGE_NOISE[0],
        "depth_noise_quadratic": RANGE_NOISE[1],
        "flying_pixels": 0.01,
    },
    "clutter": {"clutter": CLUTTER_KINDS},
    "moved_camera": {
        "partial": True,
        "fixed_camera": True,
        "depth_noise": RANGE_NOISE[0],
        "depth_noise_quadratic": RANGE_NOISE[1],
        "flying_pixels": 0.01,
        "camera_motion": (0.2, 15.0),
    },
}
DESCRIPTIONS = {
    "clean": "full surface, exact",
    "partial": "single view, a different camera per frame",
    "fixed_camera": "single view from one camera for both frames and the targets, depth noise σ = 2 mm (a "
    "robot watching from where it stands)",
    "noise": "Gaussian noise σ = 0.5% of the extent plus 2% outliers",
    "fraction": "φ as a fraction of the joint range (0..1): the screw fit must search the angle",
    "robot_camera": "fixed camera, depth noise growing with the square of the range (Kinect-like) and 1% "
    "flying pixels at depth edges",
    "clutter": "a static floor, wall and box around the object and a gripper on the moving part (a third "
    "of the points)",
    "moved_camera": "robot_camera with the sensor moved by up to 20 cm and turned 7.5-15 degrees between "
    "the frames (the methods register the static body)",
}
FEW_SHOT = (("oven", "refrigerator"), ("refrigerator", "oven"), ("door", "laptop"))
# Transfer to a new category is a question about categories, not sensors: two conditions show it,
# and its pretraining is two thirds of the training steps per condition.
FEW_SHOT_CONDITIONS = ("clean", "fixed_camera")
RANGE_CATEGORIES = ("refrigerator", "oven", "door", "table")
MULTI_PART = ("refrigerator", "table")
SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints"  # partmotion_core/checkpoints


@dataclass(frozen=True)
class Budget:
    objects: int  # objects per category in each condition's training data
    samples: int  # samples per object
    points: int  # points per cloud
    test_objects: int  # objects per category of the interpolation, extrapolation and multi-part sets
    test_per_category: int  # samples evaluated per category
    finetune_steps: int  # clean model -> each other condition
    pretrain_steps: int  # few-shot pretraining on one category; fine-tuning gets 1/20 of it
    batch_size: int
    fewshot_objects: int = 20  # of the new category (6 or more): half to test, 2 to validate, rest to tune


# objects, samples, points, test objects, test per category, fine-tune and pretrain steps, batch
QUICK = Budget(10, 2, 512, 2, 2, 20, 40, 4)
FULL = Budget(30, 6, 1024, 4, 6, 150, 200, 8)


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------
def sample_config(condition: str, points: int, pose_mode: str = "any") -> SampleConfig:
    c = dict(CONDITIONS[condition])
    units, moved = c.pop("pose_units", "joint"), c.pop("camera_motion", (0.0, 0.0))
    return SampleConfig(
        ObservationConfig(points=points, **c), pose_mode=pose_mode, pose_units=units, camera_motion=moved
    )


def datasets(condition: str, b: Budget, real: list[str]) -> dict[str, DatasetSpec]:
    """Every dataset of one condition. Test-only sets use seeds of their own, so their objects are
    instances no training set has."""
    s = lambda mode="any": sample_config(condition, b.points, mode)
    out = {
        "main": DatasetSpec(
            categories=list(CATEGORIES),
            objects_per_category=b.objects,
            samples_per_object=b.samples,
            seed=0,
            sample=s(),
        ),
        **{
            mode: DatasetSpec(
                categories=[],
                holdout_categories=list(RANGE_CATEGORIES),
                objects_per_category=b.test_objects,
                samples_per_object=b.samples,
                seed=2,
                sample=s(mode),
            )
            for mode in ("interpolate", "extrapolate")
        },
        # two-door refrigerators and two-drawer tables are drawn from more objects, then kept
        "multipart": DatasetSpec(
            categories=[],
            holdout_categories=list(MULTI_PART),
            objects_per_category=4 * b.test_objects,
            samples_per_object=b.samples,
            seed=1,
            sample=s(),
        ),
    }
    if real:
        out["real"] = DatasetSpec(
            categories=[],
            urdf=real,
            samples_per_object=max(2, b.samples // 2),
            seed=5,
            sample=replace(s(), move="one"),
        )
    if condition not in FEW_SHOT_CONDITIONS:
        return out
    for a in sorted({a for a, _ in FEW_SHOT}):
        out[f"pretrain_{a}"] = DatasetSpec(
            categories=[a], objects_per_category=b.objects, samples_per_object=b.samples, seed=4, sample=s()
        )
    for new in sorted({n for _, n in FEW_SHOT}):
        n = b.fewshot_objects
        out[f"fewshot_{new}"] = DatasetSpec(
            categories=[new],
            objects_per_category=n,
            samples_per_object=b.samples,
            seed=3,
            sample=s(),
            fractions=((n - n // 2 - 2) / n, 2 / n, (n // 2) / n),  # of 20: 8 train, 2 val, 10 test
        )
    return out


# ---------------------------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainJob:
    data: Path
    out: Path
    steps: int
    batch_size: int
    init_from: Path | None = None
    no_grid: bool = False

    def args(self) -> list[str]:
        a = [
            "--data",
            str(self.data),
            "--out",
            str(self.out),
            "--steps",
            str(self.steps),
            "--batch-size",
            str(self.batch_size),
            "--eval-every",
            str(self.steps),
            "--eval-samples",
            "16",
            "--threads",
            "1",
        ]
        if self.init_from is not None:
            a += ["--init-from", str(self.init_from)]
        return a + (["--no-grid"] if self.no_grid else [])


def run_training(jobs: list[TrainJob], workers: int, log: Path) -> None:
    """Each job once (a finished one, with its best.pt, is kept), `workers` at a time."""
    from partmotion_core.apps.train import main as train_main

    todo = [j for j in jobs if not (j.out / "best.pt").is_file()]
    if workers <= 1:  # in this process: no interpreter start per job
        for j in todo:
            if train_main(j.args() + ["--quiet"]) != 0:
                raise RuntimeError(f"training {j.out} failed")
        return
    running: list[tuple[TrainJob, subprocess.Popen]] = []
    with open(log, "a") as out:
        while todo or running:
            while todo and len(running) < workers:
                j = todo.pop(0)
                cmd = [sys.executable, "-m", "partmotion_core.apps.train", *j.args(), "--quiet"]
                running.append((j, subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)))
            time.sleep(0.5)
            for j, p in list(running):
                if p.poll() is not None:
                    running.remove((j, p))
                    if p.returncode != 0:
                        raise RuntimeError(f"training {j.out} failed (see {log})")


# ---------------------------------------------------------------------------------------------
# evaluation
# ---------------------------------------------------------------------------------------------
def _evaluate(task: dict) -> dict:
    """One table cell group: methods on a dataset split (run in a worker process)."""
    import torch

    from partmotion_core.evaluation import evaluate, identity_method, predictor_method, select
    from partmotion_core.predictor import load_predictor

    torch.set_num_threads(1)
    data = load_split(task["data"], task["split"])
    if data and task.get("joints") is not None:
        keep = data["joint_mask"].sum(1) == task["joints"]
        data = {k: v[keep] for k, v in data.items()}
    if not data or len(data["points1"]) == 0:
        return {"samples": 0}
    data = select(data, task["per_category"])
    methods = {}
    for name, spec in task["methods"].items():
        if spec == "identity":
            methods[name] = identity_method
        elif spec == "screw-fit":
            methods[name] = predictor_method(load_predictor("screw-fit", units_known=task["angles_known"]))
        elif spec.startswith("hybrid:"):
            hybrid = load_predictor("hybrid", spec[len("hybrid:") :], units_known=task["angles_known"])
            methods[name] = predictor_method(hybrid)
        else:
            methods[name] = predictor_method(load_predictor("model", spec))
    return evaluate(data, methods, with_emd=True, progress=False)


def run_evaluations(tasks: dict[str, dict], workers: int, done: Path) -> dict[str, dict]:
    """Each task once, `workers` at a time: a finished one's result is kept in `done` (a JSON file
    per task), so a run stopped during its evaluations resumes where it stopped."""
    done.mkdir(parents=True, exist_ok=True)
    path = {k: done / (k.replace("/", "__") + ".json") for k in tasks}
    todo = [k for k in tasks if not path[k].is_file()]

    def keep(k: str, result: dict) -> None:
        path[k].write_text(json.dumps(result, default=str))

    if workers <= 1:
        for k in todo:
            keep(k, _evaluate(tasks[k]))
    else:
        with ProcessPoolExecutor(workers) as pool:
            running = {pool.submit(_evaluate, tasks[k]): k for k in todo}
            for f in as_completed(running):
                keep(running[f], f.result())
    return {k: json.loads(path[k].read_text()) for k in tasks}


# ---------------------------------------------------------------------------------------------
# the whole run
# ---------------------------------------------------------------------------------------------
def _train_models(out: Path, budget: Budget, checkpoint: Path, ablation: Path, conditions, workers: int):
    """The models per condition (the given clean ones, fine-tuned for the others) and the few-shot
    pretraining and fine-tuning, trained; {condition: {"model": path, "w/o NIR": path}}."""
    models = {}
    jobs: list[TrainJob] = []
    few_shot = [c for c in conditions if c in FEW_SHOT_CONDITIONS]
    for c in conditions:
        main = out / "data" / c / "main"
        if c == "clean":
            models[c] = {"model": checkpoint, "w/o NIR": ablation}
            continue
        runs = out / "runs" / c
        m = TrainJob(main, runs / "model", budget.finetune_steps, budget.batch_size, checkpoint)
        a = TrainJob(main, runs / "nonir", budget.finetune_steps, budget.batch_size, ablation, no_grid=True)
        jobs += [m, a]
        models[c] = {"model": m.out / "best.pt", "w/o NIR": a.out / "best.pt"}
    for c in few_shot:
        for a in sorted({a for a, _ in FEW_SHOT}):
            data, run_dir = out / "data" / c / f"pretrain_{a}", out / "runs" / c / f"pretrain_{a}"
            jobs.append(TrainJob(data, run_dir, budget.pretrain_steps, budget.batch_size))
    run_training(jobs, workers, out / "train.log")
    ft_steps = max(1, budget.pretrain_steps // 20)
    jobs = []
    for c in few_shot:
        runs = out / "runs" / c
        for a, new in FEW_SHOT:
            data = out / "data" / c / f"fewshot_{new}"
            pretrained = runs / f"pretrain_{a}" / "best.pt"
            jobs.append(TrainJob(data, runs / f"{a}_to_{new}", ft_steps, budget.batch_size, pretrained))
            jobs.append(TrainJob(data, runs / f"only_{new}", ft_steps, budget.batch_size))
    run_training(jobs, workers, out / "train.log")
    return models


def _tasks(out: Path, budget: Budget, models: dict, conditions, real: list[str]) -> dict[str, dict]:
    """Every evaluation of the run: its data, methods and sample counts, by name."""
    tasks: dict[str, dict] = {}
    for c in conditions:
        base = {"per_category": budget.test_per_category, "split": "test", "angles_known": c != "fraction"}
        full = {
            "hybrid": f"hybrid:{models[c]['model']}",
            "model": str(models[c]["model"]),
            "w/o NIR": str(models[c]["w/o NIR"]),
            "screw-fit": "screw-fit",
            "identity": "identity",
        }
        d = out / "data" / c
        tasks[f"unseen/{c}"] = {**base, "data": str(d / "main"), "methods": full}
        for mode in ("interpolate", "extrapolate"):
            tasks[f"{mode}/{c}"] = {**base, "data": str(d / mode), "methods": full}
        tasks[f"multipart/{c}"] = {**base, "data": str(d / "multipart"), "methods": full, "joints": 2}
        if real:
            tasks[f"real/{c}"] = {**base, "data": str(d / "real"), "methods": full, "per_category": None}
        for a, new in FEW_SHOT if c in FEW_SHOT_CONDITIONS else ():
            r = out / "runs" / c
            tasks[f"fewshot/{a}_to_{new}/{c}"] = {
                **base,
                "data": str(d / f"fewshot_{new}"),
                "per_category": None,
                "methods": {
                    f"{a} → {new} (fine-tuned)": str(r / f"{a}_to_{new}" / "best.pt"),
                    f"{new} only (same steps)": str(r / f"only_{new}" / "best.pt"),
                    f"{a} only (zero-shot)": str(r / f"pretrain_{a}" / "best.pt"),
                    "screw-fit": "screw-fit",
                    "identity": "identity",
                },
            }
    return tasks


def run(
    out: str | Path,
    budget: Budget,
    checkpoint: Path,
    ablation: Path,
    real: list[str],
    workers: int = 1,
    conditions: tuple[str, ...] = tuple(CONDITIONS),
    progress: bool = True,
    command: str = "",
) -> dict:
    """The experiments: their data generated, their models trained, every evaluation run, and
    report.json, report.md and the figures written under out."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    say = print if progress else (lambda *a, **k: None)
    specs = {c: datasets(c, budget, real) for c in conditions}
    say(f"[{time.perf_counter() - t0:6.0f} s] data: {sum(len(v) for v in specs.values())} datasets")
    for c, group in specs.items():
        for name, spec in group.items():
            path = out / "data" / c / name
            if not (path / "manifest.json").is_file():
                generate(path, spec, workers=workers, progress=False)
    models = _train_models(out, budget, checkpoint, ablation, conditions, workers)
    say(f"[{time.perf_counter() - t0:6.0f} s] training done")
    results = run_evaluations(_tasks(out, budget, models, conditions, real), workers, out / "evaluations")
    say(f"[{time.perf_counter() - t0:6.0f} s] evaluation done")
    report = {
        "budget": asdict(budget),
        "conditions": {c: CONDITIONS[c] for c in conditions},
        "few_shot": FEW_SHOT,
        "checkpoint": str(checkpoint),
        "ablation": str(ablation),
        "command": command,
        "results": results,
        "wall_s": time.perf_counter() - t0,
    }
    (out / "report.json").write_text(json.dumps(report, indent=2, default=str))
    figures = make_figures(out, models, conditions)
    (out / "report.md").write_text(format_markdown(report, figures))
    say(f"[{time.perf_counter() - t0:6.0f} s] wrote {out / 'report.md'}")
    return report


# ---------------------------------------------------------------------------------------------
# figures and the report
# ---------------------------------------------------------------------------------------------
def make_figures(out: Path, models: dict, conditions) -> list[Path]:
    from partmotion_core.apps.figures import motion_field_figure, pose_strip_figure
    from partmotion_core.data.render import prediction_sheet
    from partmotion_core.evaluation import first_per_category, predictor_method
    from partmotion_core.predictor import load_predictor

    paths, loaded = [], {}
    baseline = predictor_method(load_predictor("screw-fit"))
    for c in [c for c in ("clean", "fixed_camera") if c in conditions]:
        data, model = loaded[c] = (
            load_split(out / "data" / c / "main", "test"),
            load_predictor("model", models[c]["model"]),
        )
        rows = first_per_category(data)
        methods = {
            "hybrid": predictor_method(load_predictor("hybrid", models[c]["model"])),
            "model": predictor_method(model),
            "screw-fit": baseline,
        }
        preds = {name: np.stack([m(data, i).points for i in rows]) for name, m in methods.items()}
        paths.append(prediction_sheet(data, preds, out / f"before_after_{c}.png", rows))
    if "clean" in loaded:
        data, model = loaded["clean"]
        for category in ("door", "laptop"):
            idx = np.flatnonzero(data["category"] == category)
            if len(idx):
                paths.append(
                    motion_field_figure(model, data, int(idx[0]), out / f"motion_field_{category}.png")
                )
        strips = load_split(out / "data" / "clean" / "extrapolate", "test")
        paths.append(pose_strip_figure(model, strips, first_per_category(strips), out / "pose_strips.png"))
    return paths


def _cell(m: dict | None, key: str, ident: dict | None = None) -> str:
    if not m or m.get(key) is None:
        return "-"
    if ident and ident.get(key):
        return f"{m[key]:.2f} ({m[key] / ident[key]:.2f}×)"
    return f"{m[key]:.2f}"


def _table(
    results: dict, prefix: str, conditions, key: str, group: str = "overall", with_ratio: bool = True
) -> list[str]:
    """Rows: methods; columns: conditions. `group`: "overall" or a category."""
    present = [
        c for c in conditions if f"{prefix}/{c}" in results and results[f"{prefix}/{c}"].get("samples", 1)
    ]
    if not present:
        return ["(no samples)"]
    cells = {
        c: (
            results[f"{prefix}/{c}"]["overall"]
            if group == "overall"
            else results[f"{prefix}/{c}"]["per_category"].get(group)
        )
        for c in present
    }
    methods = [m for m, v in next(v for v in cells.values() if v).items() if isinstance(v, dict)]
    lines = ["| method | " + " | ".join(present) + " |", "| --- |" + " --- |" * len(present)]
    if key == "emd":
        lines.append(
            "| *sampling floor* | "
            + " | ".join(f"{cells[c]['emd_floor']:.2f}" if cells[c] else "-" for c in present)
            + " |"
        )
    for m in methods:
        row = [
            _cell(
                cells[c].get(m) if cells[c] else None,
                key,
                (cells[c] or {}).get("identity") if with_ratio else None,
            )
            for c in present
        ]
        lines.append(f"| {m} | " + " | ".join(row) + " |")
    return lines


COMPARED = ("hybrid", "model", "screw-fit")  # the methods a user chooses between


def verdicts(results: dict, prefix: str, conditions) -> list[str]:
    """Per condition, which of the compared methods has the lowest moving-part EPE overall, and
    in how many categories each is lowest (a difference under 2% is a tie, counted for neither)."""
    lines = []
    for c in conditions:
        r = results.get(f"{prefix}/{c}")
        if not r or not r.get("samples", 1) or "overall" not in r:
            continue
        names = [m for m in COMPARED if m in r["overall"]]
        overall = {m: r["overall"][m]["epe_moving"] for m in names}
        if len(names) < 2 or any(v is None for v in overall.values()):  # no moving points in these samples
            continue
        scored = {
            k: v for k, v in r["per_category"].items() if all(v[m]["epe_moving"] is not None for m in names)
        }

        def lowest(values: dict[str, float]) -> str | None:
            ranked = sorted(values, key=values.get)
            return None if values[ranked[1]] < 1.02 * values[ranked[0]] else ranked[0]

        best = lowest(overall)
        wins = {
            m: [k for k, v in scored.items() if lowest({n: v[n]["epe_moving"] for n in names}) == m]
            for m in names
        }
        lines.append(
            f"- **{c}**: "
            + ("a tie" if best is None else f"{best} wins")
            + " overall (moving-part EPE: "
            + ", ".join(f"{m} {overall[m]:.2f}" for m in names)
            + "); lowest in "
            + "; ".join(
                f"{m} {len(w)} of {len(scored)}" + (f" ({', '.join(w)})" if w else "")
                for m, w in wins.items()
            )
            + "."
        )
    return lines


def _intro(report: dict, conds: list[str]) -> list[str]:
    """The budget, the conditions and the command that produced the report."""
    b = report["budget"]
    md = [
        "# PartMotion experiments",
        "",
        f"Budget: {b['objects']} objects per category × {b['samples']} sample(s) at {b['points']} "
        f"points per condition; at most {b['test_per_category']} test samples per category; condition "
        f"fine-tunes {b['finetune_steps']} steps, few-shot pretraining {b['pretrain_steps']} steps "
        f"and fine-tuning {max(1, b['pretrain_steps'] // 20)} (batch {b['batch_size']}). Wall time "
        f"{report['wall_s'] / 60:.0f} min. Metrics ×100 in the canonical frame (largest extent "
        "1); PAE in degrees; ratios (×) are to the identity (I1 returned unchanged). EPE moving: "
        "mean end-point error of the moving part.",
        "",
        "Conditions: " + "; ".join(f"**{c}**: {DESCRIPTIONS[c]}" for c in conds) + ".",
        "",
    ]
    if report.get("command"):
        md += ["Produced by:", "", "```bash", report["command"], "```", ""]
    return md


def _unseen(res: dict, conds: list[str], report: dict) -> list[str]:
    """Section 1: unseen objects of the training categories (paper Table 1)."""
    md: list[str] = []
    md += [
        "## 1. Unseen objects of the training categories (paper Table 1)",
        "",
        "### Moving-part EPE, all categories",
        "",
    ]
    md += (
        _table(res, "unseen", conds, "epe_moving")
        + [""]
        + ["Who wins, per condition:", ""]
        + verdicts(res, "unseen", conds)
        + [""]
    )
    md += (
        ["### EMD (paper metric), all categories", ""]
        + _table(res, "unseen", conds, "emd", with_ratio=False)
        + [""]
    )
    for cat in CATEGORIES:
        if any(cat in res.get(f"unseen/{c}", {}).get("per_category", {}) for c in conds):
            md += (
                [f"#### {cat}: moving-part EPE / EMD", ""]
                + _table(res, "unseen", conds, "epe_moving", cat)
                + [""]
            )
            md += _table(res, "unseen", conds, "emd", cat, with_ratio=False) + [""]
    return md


def _few_shot(res: dict, conds: list[str], report: dict) -> list[str]:
    """Section 2: few-shot transfer to a new category (paper Table 2)."""
    md: list[str] = []
    few = [c for c in conds if c in FEW_SHOT_CONDITIONS]
    md += [
        "## 2. Few-shot transfer to a new category (paper Table 2)",
        "",
        (f"Under {' and '.join(few)} only" if few else f"Run under {' and '.join(FEW_SHOT_CONDITIONS)} only")
        + ": transfer is a question about categories, and its pretraining is two thirds of each "
        "condition's training.",
        "",
    ]
    for a, new in report["few_shot"]:
        md += (
            [f"### {a} → {new}: moving-part EPE", ""]
            + _table(res, f"fewshot/{a}_to_{new}", conds, "epe_moving")
            + [""]
        )
        md += (
            [f"### {a} → {new}: EMD", ""]
            + _table(res, f"fewshot/{a}_to_{new}", conds, "emd", with_ratio=False)
            + [""]
        )
    return md


def _cd_pae(res: dict, conds: list[str], report: dict) -> list[str]:
    """Section 3: CD and PAE (paper Table 3)."""
    md: list[str] = []
    md += ["## 3. CD and PAE (paper Table 3), unseen objects", "", "### Chamfer distance", ""]
    md += _table(res, "unseen", conds, "cd", with_ratio=False) + ["", "### PAE (revolute parts, degrees)", ""]
    md += _table(res, "unseen", conds, "pae", with_ratio=False) + [
        "",
        "### Translation error (prismatic parts)",
        "",
    ]
    md += _table(res, "unseen", conds, "pte", with_ratio=False) + [""]
    return md


def _poses(res: dict, conds: list[str], report: dict) -> list[str]:
    """Sections 4 and 5: interpolation and extrapolation of φ, multi-part objects."""
    md: list[str] = []
    md += ["## 4. Interpolation and extrapolation of φ (paper Table 4): refrigerator, oven, door, table", ""]
    for mode in ("interpolate", "extrapolate"):
        md += [f"### {mode}: moving-part EPE", ""] + _table(res, mode, conds, "epe_moving") + [""]
        md += [f"### {mode}: EMD", ""] + _table(res, mode, conds, "emd", with_ratio=False) + [""]
        md += ["Who wins:", ""] + verdicts(res, mode, conds) + [""]
    md += (
        [
            "## 5. Multi-part objects: two-door refrigerators, two-drawer tables (φ a 2-vector)",
            "",
            "### moving-part EPE",
            "",
        ]
        + _table(res, "multipart", conds, "epe_moving")
        + [""]
    )
    md += ["### EMD", ""] + _table(res, "multipart", conds, "emd", with_ratio=False) + [""]
    return md


def _real_and_joints(res: dict, conds: list[str], report: dict) -> list[str]:
    """Sections 6 and 7: the real objects, and the joints read off the frames."""
    md: list[str] = []
    if any(k.startswith("real/") for k in res):
        md += [
            "## 6. Real PartNet-Mobility objects, zero-shot (never trained on)",
            "",
            "### moving-part EPE",
            "",
        ]
        md += (
            _table(res, "real", conds, "epe_moving")
            + ["", "### EMD", ""]
            + _table(res, "real", conds, "emd", with_ratio=False)
            + [""]
        )
        md += ["Who wins:", ""] + verdicts(res, "real", conds) + [""]
    else:
        md += ["## 6. Real objects", "", "Skipped: `../shared/real_objects` was not found.", ""]
    md += [
        "## 7. The joints read off the two frames (no joint labels): unseen and real objects",
        "",
        "Median axis error (degrees; sign-free), median pivot distance from the true axis line "
        "(×100, revolute), median slide direction error (degrees) and mean moving-part IoU, per "
        "method that gives joints.",
        "",
    ]
    for prefix in ("unseen", "real"):
        if any(k.startswith(f"{prefix}/") for k in res):
            for key, title in (
                ("axis", "axis error °"),
                ("pivot", "pivot distance"),
                ("slide", "slide direction error °"),
                ("iou", "moving-part IoU"),
            ):
                md += (
                    [f"### {prefix}: {title}", ""] + _table(res, prefix, conds, key, with_ratio=False) + [""]
                )
    return md


def format_markdown(report: dict, figures: list[Path]) -> str:
    res, conds = report["results"], list(report["conditions"])
    md = _intro(report, conds)
    for section in (_unseen, _few_shot, _cd_pae, _poses, _real_and_joints):
        md += section(res, conds, report)
    md += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures] + [""]
    return "\n".join(md)


def real_objects(root: Path) -> list[str]:
    return sorted(str(p) for p in root.glob("*/mobility.urdf")) if root.is_dir() else []


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-experiments", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--quick", action="store_true", help="a small budget: minutes on a 2-core CPU")
    p.add_argument(
        "--checkpoint", type=Path, default=SHIPPED / "default.pt", help="the clean-condition model"
    )
    p.add_argument(
        "--ablation",
        type=Path,
        default=SHIPPED / "ablation_no_grid.pt",
        help="the clean-condition w/o-NIR model",
    )
    p.add_argument(
        "--real",
        type=Path,
        default=Path("../shared/real_objects"),
        help="PartNet-Mobility objects (skipped when absent)",
    )
    p.add_argument(
        "--jobs", type=int, default=min(2, os.cpu_count() or 1), help="processes for training and evaluation"
    )
    args = p.parse_args(argv)
    try:
        for path in (args.checkpoint, args.ablation):
            if not path.is_file():
                raise FileNotFoundError(f"checkpoint {path} does not exist")
        run(
            args.out,
            QUICK if args.quick else FULL,
            args.checkpoint,
            args.ablation,
            real_objects(args.real),
            args.jobs,
            command="partmotion-experiments " + " ".join(argv if argv is not None else sys.argv[1:]),
        )
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"partmotion-experiments: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
