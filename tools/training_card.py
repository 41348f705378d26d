"""Write partmotion_core/checkpoints/TRAINING_CARD.md from a checkpoint and its evaluation reports.

python tools/training_card.py CKPT --test test.json --real real.json \
    [--section "TITLE=report.json"] --command "..." --out CARD.md
"""

import argparse
import json
from pathlib import Path

import torch

METHODS = ["hybrid", "model", "w/o NIR", "screw-fit", "identity"]


def table(report: dict, methods: list[str]) -> list[str]:
    lines = [
        "| category | method | EMD (floor) | CD | EPE | EPE moving | ×identity | PAE ° | PTE |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    groups = list(report["per_category"].items()) + [("**all**", report["overall"])]
    for name, r in groups:
        ident = r["identity"]["epe_moving"]
        for m in methods:
            if m not in r:
                continue
            v = r[m]
            cell = lambda k: "-" if v.get(k) is None else f"{v[k]:.2f}"
            ratio = f"{v['epe_moving'] / ident:.2f}" if v.get("epe_moving") is not None and ident else "-"
            emd = f"{v['emd']:.2f} ({r['emd_floor']:.2f})" if v.get("emd") is not None else "-"
            lines.append(
                f"| {name} | {m} | {emd} | {cell('cd')} | {cell('epe')} | {cell('epe_moving')} | {ratio} | "
                f"{cell('pae')} | {cell('pte')} |"
            )
    return lines


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("checkpoint")
    p.add_argument("--test", required=True)
    p.add_argument("--real", default=None)
    p.add_argument("--command", action="append", default=[])
    p.add_argument("--out", required=True)
    p.add_argument("--note", action="append", default=[], help="a line about how the checkpoint came to be")
    p.add_argument(
        "--section",
        action="append",
        default=[],
        metavar="TITLE=REPORT",
        help="one more table, from an evaluation report",
    )
    a = p.parse_args()
    ckpt = torch.load(a.checkpoint, map_location="cpu", weights_only=True)
    test = json.loads(Path(a.test).read_text())
    specs = ckpt["data"].get("specs", [ckpt["data"]["spec"]])
    lines = [
        "# Training card: the shipped default checkpoint",
        "",
        f"- model: `{ckpt['model_config']}`",
        f"- training: `{ckpt['train_config']}`",
        f"- steps: {ckpt['step']}, wall time {ckpt['wall_s'] / 60:.0f} min on the 2-core CPU development "
        "machine (one torch thread; a second run shared the machine)",
        *[
            f"- data{f' {i + 1} of {len(specs)}' if len(specs) > 1 else ''}: procedural categories "
            f"{spec['categories']}, {spec['objects_per_category']} objects per category, "
            f"{spec['samples_per_object']} samples per object, seed {spec['seed']}, "
            f"observation {spec['sample']['observation']}, pose mode `{spec['sample']['pose_mode']}`, "
            f"moving `{spec['sample'].get('move', 'all')}` joints; splits by object instance (80/10/10)"
            for i, spec in enumerate(specs)
        ],
        "- validation at the chosen step: "
        + json.dumps({k: round(v, 2) for k, v in ckpt["metrics"].items()}),
        f"- torch {ckpt['torch']}",
        *[f"- {n}" for n in a.note],
        "",
        "Commands:",
        "",
        "```bash",
        *a.command,
        "```",
        "",
        "## Test split (unseen instances, φ3 over each joint's range; ×100, canonical frame)",
        "",
        *table(test, METHODS),
    ]
    if a.real:
        real = json.loads(Path(a.real).read_text())
        lines += [
            "",
            "## Real PartNet-Mobility objects, zero-shot (one joint moves per sample)",
            "",
            *table(real, METHODS),
        ]
    for item in a.section:
        title, _, path = item.partition("=")
        lines += ["", f"## {title}", "", *table(json.loads(Path(path).read_text()), METHODS)]
    Path(a.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
