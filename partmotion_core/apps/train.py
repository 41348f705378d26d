"""partmotion-train: train the model on a generated dataset, one process or `torchrun` DDP.

  partmotion-train --data DIR [DIR ...] --out RUN [--preset default|paper] [--steps S] [--resume]
  torchrun --nproc_per_node=2 -m partmotion_core.apps.train --data DIR --out RUN

Every rank runs the same loop on its own batches (DDP averages gradients; gloo on the CPU,
nccl on GPUs); rank 0 validates, logs (log.csv, log.json, curves.png) and writes checkpoints
(last.pt, best.pt by validation moving-part EPE).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from partmotion_core.checkpoint import load_checkpoint, save_checkpoint
from partmotion_core.data.dataset import load_splits, pad_joints, read_manifests
from partmotion_core.metrics import emd_loss, epe_loss
from partmotion_core.model import PRESETS, ModelConfig, PartMotionModel

# a batch's tensors that PartMotionModel.forward takes, in its order
MODEL_INPUTS = ("points1", "pose1", "points2", "pose2", "pose3", "mask")


@dataclass
class TrainConfig:
    steps: int = 3000
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-5
    moving_weight: float = 3.0  # extra weight of moving-part points in the loss (see training_loss)
    eval_every: int = 250
    eval_samples: int = 128
    seed: int = 0
    # "door=3,table=2": draw a category's samples that many times as often (unnamed ones: 1),
    # so categories the model finds hard get more of the steps
    category_weights: str = ""

    def __post_init__(self):
        parse_category_weights(self.category_weights)


def parse_category_weights(text: str) -> dict[str, float]:
    """'door=3,table=2' -> {'door': 3.0, 'table': 2.0}; ValueError with one sentence otherwise."""
    weights = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        name, sep, value = item.partition("=")
        try:
            w = float(value) if sep else float("nan")
        except ValueError:
            w = float("nan")
        if not name.strip() or not np.isfinite(w) or w < 0:
            raise ValueError(f"category_weights wants 'name=weight,...' with weights >= 0, got '{item}'")
        weights[name.strip()] = w
    return weights


def sample_weights(categories: np.ndarray, text: str) -> torch.Tensor | None:
    """Per-sample draw weights for `category_weights`, or None for uniform draws."""
    weights = parse_category_weights(text)
    if not weights:
        return None
    unknown = sorted(set(weights) - set(categories.tolist()))
    if unknown:
        raise ValueError(f"category_weights names categories the training split lacks: {', '.join(unknown)}")
    w = torch.tensor([weights.get(c, 1.0) for c in categories.tolist()], dtype=torch.float64)
    if w.sum() == 0:
        raise ValueError("category_weights gives every training sample weight 0")
    return w


class Batches:
    """A split held in memory; batches subsample each cloud to the model's point count."""

    def __init__(self, data: dict[str, np.ndarray], n_joints: int):
        if not data:
            raise ValueError("the split is empty")
        j = data["pose1"].shape[1]
        if j > n_joints:
            raise ValueError(f"the data has {j} joints, the model takes {n_joints}")
        data = pad_joints(data, n_joints)
        self.t = {
            k: torch.from_numpy(np.ascontiguousarray(data[k]))
            for k in ("points1", "points2", "points3", "target1", "labels1")
        }
        for k in ("pose1", "pose2", "pose3", "joint_axis", "joint_point", "joint_rate"):
            self.t[k] = torch.from_numpy(data[k].astype(np.float32))
        self.t["mask"] = torch.from_numpy(data["joint_mask"])
        self.t["joint_type"] = torch.from_numpy(data["joint_type"].astype(np.int64))
        self.categories = np.asarray(data["category"])
        self.size = len(data["points1"])
        self.n_points = data["points1"].shape[1]

    def get(self, idx: torch.Tensor, points: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
        b = len(idx)
        take = min(points, self.n_points)

        def subset():
            return torch.argsort(torch.rand(b, self.n_points, generator=gen), dim=1)[:, :take]

        s1, s2, s3 = subset(), subset(), subset()
        pick = lambda x, s: torch.gather(x[idx], 1, s.unsqueeze(-1).expand(-1, -1, 3) if x.ndim == 3 else s)
        return {
            "points1": pick(self.t["points1"], s1),
            "target1": pick(self.t["target1"], s1),
            "labels1": pick(self.t["labels1"], s1).long(),
            "points2": pick(self.t["points2"], s2),
            "points3": pick(self.t["points3"], s3),
            "pose1": self.t["pose1"][idx],
            "pose2": self.t["pose2"][idx],
            "pose3": self.t["pose3"][idx],
            "mask": self.t["mask"][idx],
            "joint_type": self.t["joint_type"][idx],
            "joint_axis": self.t["joint_axis"][idx],
            "joint_point": self.t["joint_point"][idx],
            "joint_rate": self.t["joint_rate"][idx],
        }


def screw_targets(batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """Per point and joint, the screw the generator knows: (target (B, N, J, 9), weight (B, N, J, 9)).

    A point moved by revolute joint j has w_j = axis, c_j = its foot on the axis, v_j = 0; by
    prismatic joint j, w_j = 0, v_j = axis (c free); for every other joint w = v = 0 (c free).
    Rates are per unit of φ: times joint_rate, the joint motion one unit of φ makes (1 for φ in
    radians and canonical lengths, the joint's range for φ as a fraction of it)."""
    x, labels = batch["points1"], batch["labels1"]
    axis, point, jtype = batch["joint_axis"], batch["joint_point"], batch["joint_type"]
    b, n = labels.shape
    j = axis.shape[1]
    mine = labels.unsqueeze(-1) == torch.arange(j, device=labels.device)  # (B, N, J)
    revolute = mine & (jtype == 0).unsqueeze(1)
    prismatic = mine & (jtype == 1).unsqueeze(1)
    a = axis.unsqueeze(1).expand(b, n, j, 3)
    rel = x.unsqueeze(2) - point.unsqueeze(1)
    foot = point.unsqueeze(1) + (rel * a).sum(-1, keepdim=True) * a
    rate = a * batch["joint_rate"].view(b, 1, j, 1)
    target = torch.cat(
        [rate * revolute.unsqueeze(-1), foot * revolute.unsqueeze(-1), rate * prismatic.unsqueeze(-1)], -1
    )
    weight = torch.ones_like(target)
    weight[..., 3:6] = revolute.unsqueeze(-1).float()
    return target, weight


def training_loss(pred: torch.Tensor, screw: torch.Tensor, batch: dict, tcfg: TrainConfig) -> torch.Tensor:
    """End-point error of Î3 against the generator's correspondences plus the screws' squared error
    against its joints (screw_targets), moving points weighted moving_weight. The paper trains with
    EMD alone; with correspondences known, the EPE and the screw targets are a shorter path within
    the CPU budget (the model's departures are listed in partmotion_core.model)."""
    target, weight = screw_targets(batch)
    w1 = 1.0 + (tcfg.moving_weight - 1.0) * (batch["labels1"] >= 0).float()
    per_point = (weight * (screw - target) ** 2).sum((-1, -2))
    return epe_loss(pred, batch["target1"], w1) + (w1 * per_point).sum() / w1.sum()


def spread(size: int, n: int) -> torch.Tensor:
    """min(n, size) indices of 0..size-1, evenly spaced, first and last included."""
    return torch.linspace(0, size - 1, min(n, size)).round().long()


@torch.no_grad()
def validate(model: PartMotionModel, batches: Batches, n: int, device: str) -> dict[str, float]:
    """Moving-part and overall EPE, and EMD on 512-point subsets, over n samples spread evenly
    through the split (splits are stored category by category, so its first n would be one)."""
    model.eval()
    gen = torch.Generator().manual_seed(1234)
    idx = spread(batches.size, n)
    epe_all, epe_mov, id_mov, emd_vals = [], [], [], []
    for chunk in idx.split(16):
        b = {k: v.to(device) for k, v in batches.get(chunk, model.cfg.points, gen).items()}
        pred = model(*(b[k] for k in MODEL_INPUTS))
        d = (pred - b["target1"]).norm(dim=-1)
        d0 = (b["points1"] - b["target1"]).norm(dim=-1)
        mov = b["labels1"] >= 0
        epe_all.append(d.mean(1))
        epe_mov.append((d * mov).sum(1) / mov.sum(1).clamp(min=1))
        id_mov.append((d0 * mov).sum(1) / mov.sum(1).clamp(min=1))
        w = torch.ones_like(d[:, :512])
        emd_vals.append(
            torch.stack(
                [
                    emd_loss(pred[i : i + 1, :512], b["points3"][i : i + 1, :512], w[i : i + 1], w[i : i + 1])
                    for i in range(len(chunk))
                ]
            )
        )
    model.train()
    cat = lambda xs: float(torch.cat(xs).mean()) * 100
    return {
        "val_epe": cat(epe_all),
        "val_epe_moving": cat(epe_mov),
        "val_identity_epe_moving": cat(id_mov),
        "val_emd512": cat(emd_vals),
    }


def plot_curves(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.5))
    a.plot([r["step"] for r in rows], [r["loss"] for r in rows], lw=0.8)
    a.set(xlabel="step", ylabel="training loss", yscale="log")
    val = [r for r in rows if "val_epe_moving" in r]
    if val:
        s = [r["step"] for r in val]
        b.plot(s, [r["val_epe_moving"] for r in val], "o-", label="model, moving part")
        b.plot(s, [r["val_identity_epe_moving"] for r in val], "--", label="identity, moving part")
        b.plot(s, [r["val_epe"] for r in val], "o-", label="model, all points")
        b.set(xlabel="step", ylabel="validation EPE ×100")
        b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def setup_distributed() -> tuple[int, int, str]:
    """(rank, world size, device); initialises the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    device = "cuda" if torch.cuda.is_available() else "cpu"
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device == "cuda" else "gloo")
    rank = dist.get_rank() if world > 1 else 0
    if device == "cuda":
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        device = f"cuda:{local}"
    return rank, world, device


def initial_model(
    mcfg: ModelConfig, n_joints: int, init_from: str | Path | None, device: str
) -> PartMotionModel:
    """A fresh model of mcfg, or for fine-tuning init_from's architecture and weights; ValueError
    if the data has more joints than the model takes."""
    init = None
    if init_from is not None:
        init, _ = load_checkpoint(init_from, device)
        mcfg = init.cfg
    if n_joints > mcfg.n_joints:
        takes = "the model" if init is None else str(init_from)
        raise ValueError(f"the dataset has objects with {n_joints} joints; {takes} takes {mcfg.n_joints}")
    model = PartMotionModel(mcfg).to(device)
    if init is not None:
        model.load_state_dict(init.state_dict())
    return model


def one_cycle(
    opt: torch.optim.Optimizer, tcfg: TrainConfig, start: int
) -> torch.optim.lr_scheduler.LRScheduler:
    """The learning-rate schedule, replayed to step `start` when resuming (cheap, and exact)."""
    if tcfg.steps >= 20:
        sched = torch.optim.lr_scheduler.OneCycleLR(
            opt, max_lr=tcfg.lr, total_steps=tcfg.steps, pct_start=max(0.05, 3.0 / tcfg.steps)
        )
    else:  # smoke-test runs: too short for a one-cycle schedule
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)
    with warnings.catch_warnings():  # replaying the schedule without optimiser steps is intended
        warnings.simplefilter("ignore", UserWarning)
        for _ in range(start):
            sched.step()
    return sched


def resume_from(out: Path, model: PartMotionModel, opt: torch.optim.Optimizer, device: str):
    """out/last.pt's weights and optimiser into model and opt: (its step, wall time, log rows up to
    it, best validation moving-part EPE so far)."""
    _, ckpt = load_checkpoint(out / "last.pt", device)
    model.load_state_dict(ckpt["model"])
    opt.load_state_dict(ckpt["optimizer"])
    start = ckpt["step"]
    rows = []
    if (out / "log.json").is_file():
        rows = [r for r in json.loads((out / "log.json").read_text()) if r["step"] <= start]
    best = min([r["val_epe_moving"] for r in rows if "val_epe_moving" in r], default=float("inf"))
    return start, ckpt["wall_s"], rows, best


def check_replicas(model: PartMotionModel, world: int, rank: int, rows: list[dict], out: Path) -> None:
    """DDP keeps replicas identical; check it rather than trust it (logged, RuntimeError if not).
    Then the ranks meet, so they leave together: a rank that exited while rank 0 still wrote the
    logs now and then aborted at its interpreter's exit (docs/journal.md, "the DDP test's abort")."""
    checksum = torch.stack([p.detach().double().sum() for p in model.parameters()]).sum().reshape(1).cpu()
    gathered = [torch.zeros_like(checksum) for _ in range(world)]
    dist.all_gather(gathered, checksum)
    agree = all(torch.equal(g, gathered[0]) for g in gathered)
    if rank == 0:
        rows[-1]["ranks_agree"] = agree
        rows[-1]["world_size"] = world
        write_logs(out, rows)
    dist.barrier()
    if not agree:
        raise RuntimeError(f"DDP ranks ended with different weights: {[float(g) for g in gathered]}")


def _draw(
    train_b: Batches, draw: torch.Tensor | None, tcfg: TrainConfig, gen: torch.Generator
) -> torch.Tensor:
    """A batch's sample indices: uniform, or by the categories' weights."""
    if draw is None:
        return torch.randint(0, train_b.size, (tcfg.batch_size,), generator=gen)
    return torch.multinomial(draw, tcfg.batch_size, replacement=True, generator=gen)


def _train_step(net, model: PartMotionModel, opt, batch: dict, tcfg: TrainConfig, device) -> float:
    """One optimiser step on a batch; its loss."""
    batch = {k: v.to(device) for k, v in batch.items()}
    pred, screw = net(*(batch[k] for k in MODEL_INPUTS), return_screw=True)
    loss = training_loss(pred, screw, batch, tcfg)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
    opt.step()
    return loss.item()


def _save(
    out: Path, model, tcfg: TrainConfig, manifest: dict, opt, row: dict, best: float, last: bool
) -> float:
    """last.pt at this step, and best.pt where the validation moving-part EPE is the best yet (or
    at the last step, with no validation split); the best EPE so far."""
    metrics = {k: v for k, v in row.items() if k.startswith("val_")}
    save_checkpoint(out / "last.pt", model, tcfg, manifest, row["step"], opt, metrics, row["wall_s"])
    if row.get("val_epe_moving", float("inf")) < best or last:
        best = row.get("val_epe_moving", best)
        save_checkpoint(out / "best.pt", model, tcfg, manifest, row["step"], None, metrics, row["wall_s"])
    return best


def train(
    data: str | Path | Sequence[str | Path],
    out: str | Path,
    mcfg: ModelConfig,
    tcfg: TrainConfig,
    resume: bool = False,
    init_from: str | Path | None = None,
    progress: bool = True,
) -> Path:
    """Train on one dataset directory or several together (their splits concatenated); the path of
    the best checkpoint (by validation moving-part EPE)."""
    rank, world, device = setup_distributed()
    out = Path(out)
    roots = [data] if isinstance(data, (str, Path)) else list(data)
    manifest = read_manifests(roots)
    torch.manual_seed(tcfg.seed)
    model = initial_model(mcfg, manifest["n_joints"], init_from, device)
    train_b = Batches(load_splits(roots, "train"), model.cfg.n_joints)
    draw = sample_weights(train_b.categories, tcfg.category_weights)
    val_data = load_splits(roots, "val")
    val_b = Batches(val_data, model.cfg.n_joints) if val_data else None
    opt = torch.optim.AdamW(model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    start, wall0, rows, best = 0, 0.0, [], float("inf")
    if resume and (out / "last.pt").is_file():
        start, wall0, rows, best = resume_from(out, model, opt, device)
    net = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    sched = one_cycle(opt, tcfg, start)
    gen = torch.Generator().manual_seed(tcfg.seed * 1000 + rank + start)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter() - wall0
    quiet = rank != 0 or not progress
    bar = tqdm(range(start, tcfg.steps), initial=start, total=tcfg.steps, desc="train", disable=quiet)
    for step in bar:
        loss = _train_step(
            net, model, opt, train_b.get(_draw(train_b, draw, tcfg, gen), model.cfg.points, gen), tcfg, device
        )
        sched.step()
        if rank != 0:
            continue
        row = {
            "step": step + 1,
            "loss": loss,
            "lr": sched.get_last_lr()[0],
            "wall_s": time.perf_counter() - t0,
        }
        done = step + 1 == tcfg.steps
        if val_b is not None and ((step + 1) % tcfg.eval_every == 0 or done):
            row.update(validate(model, val_b, tcfg.eval_samples, device))
            bar.set_postfix(val_epe_moving=f"{row['val_epe_moving']:.2f}")
        rows.append(row)
        if "val_epe_moving" in row or done:
            best = _save(out, model, tcfg, manifest, opt, row, best, val_b is None and done)
            write_logs(out, rows)
    bar.close()
    if world > 1:
        check_replicas(model, world, rank, rows, out)
    return out / "best.pt"


def write_logs(out: Path, rows: list[dict]) -> None:
    (out / "log.json").write_text(json.dumps(rows))
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k != "step", k))
    with open(out / "log.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    plot_curves(rows, out / "curves.png")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-train", description=__doc__.splitlines()[0])
    p.add_argument(
        "--data",
        required=True,
        type=Path,
        nargs="+",
        help="one dataset directory or several, trained on together",
    )
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--preset", choices=sorted(PRESETS), default="default")
    p.add_argument("--no-grid", action="store_true", help="the w/o-NIR ablation: decode per-point features")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument(
        "--init-from", type=Path, default=None, help="start from this checkpoint's weights (fine-tuning)"
    )
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads per process")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    defaults = TrainConfig()
    for name in asdict(defaults):
        value = getattr(defaults, name)
        p.add_argument(f"--{name.replace('_', '-')}", type=type(value), default=value)
    args = p.parse_args(argv)
    try:
        if args.threads:
            torch.set_num_threads(args.threads)
        mcfg = PRESETS[args.preset]
        manifest = read_manifests(args.data)
        mcfg = replace(
            mcfg,
            n_joints=max(mcfg.n_joints, manifest["n_joints"]),
            use_grid=not args.no_grid,
        )
        tcfg = TrainConfig(**{k: getattr(args, k) for k in asdict(defaults)})
        best = train(
            args.data,
            args.out,
            mcfg,
            tcfg,
            resume=args.resume,
            init_from=args.init_from,
            progress=not args.quiet,
        )
        if int(os.environ.get("RANK", "0")) == 0:
            print(f"best checkpoint: {best}")
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"partmotion-train: error: {e}", file=sys.stderr)
        return 1
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    sys.exit(main())
