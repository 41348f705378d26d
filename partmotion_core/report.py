"""The evaluations' report: every metric summarised over samples as it is printed (a mean ×100,
medians where a few outliers must not hide the typical case), and the markdown tables that
partmotion-eval, the experiments, the bag replay and the benchmarks print."""

from __future__ import annotations

import numpy as np

from partmotion_core.metrics import ARTICULATION_METRICS, POINT_METRICS

METRICS = POINT_METRICS + ARTICULATION_METRICS
COLUMNS = ("emd", "cd", "epe", "epe_moving", "ratio", "epe_static", "epe_clutter", "pae", "pte")
COLUMNS += ARTICULATION_METRICS
HEADERS = dict(
    zip(COLUMNS, ("EMD", "CD", "EPE", "EPE moving", "×identity", "EPE static", "EPE clutter", "PAE °", "PTE"))
) | {"axis": "axis °", "pivot": "pivot", "slide": "slide °", "iou": "IoU", "type": "type right"}
UNSCALED = ("pae", "axis", "slide", "iou", "type")  # degrees and ratios; the rest are lengths, reported ×100
MEDIANS = ("axis", "pivot", "slide")  # a few joints found on the wrong edge must not hide the typical one


def summary(metric: str, values, median: bool = False) -> float | None:
    """A metric over samples as reported: the mean (the median for MEDIANS, or asked), ×100
    unless UNSCALED; None where no sample has it."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    if not len(v):
        return None
    middle = np.median(v) if median or metric in MEDIANS else v.mean()
    return float(middle * (1 if metric in UNSCALED else 100))


def camera_summary(rows: list[dict]) -> dict[str, float | None]:
    """The camera metrics over samples: medians and 90th percentiles of the errors (moved
    cameras), the share of samples whose stillness was called right."""
    out: dict[str, float | None] = {}
    for k in ("camera_deg", "camera_mm"):
        v = np.array([r[k] for r in rows if k in r])
        out[f"{k}_median"] = float(np.median(v)) if len(v) else None
        out[f"{k}_p90"] = float(np.percentile(v, 90)) if len(v) else None
    right = [r["still_right"] for r in rows if "still_right" in r]
    out["still_right"] = float(np.mean(right)) if right else None
    out["moved"] = int(sum("camera_deg" in r for r in rows))
    return out


def _cells(m: dict, keys) -> str:
    """A table row's cells: each metric to two decimals, '-' where a method has none."""
    return " | ".join("-" if m.get(k) is None else f"{m[k]:.2f}" for k in keys)


def format_report(report: dict) -> str:
    lines = []
    for group, r in list(report["per_category"].items()) + [("overall", report["overall"])]:
        floor = r.get("emd_floor")
        lines.append(
            f"\n### {group} ({r['samples']} samples"
            + (f", EMD floor {floor:.2f})" if floor is not None else ")")
        )
        lines.append("| method | " + " | ".join(HEADERS[k] for k in COLUMNS) + " | refused |")
        lines.append("| --- " * (len(COLUMNS) + 2) + "|")
        for name, m in r.items():
            if isinstance(m, dict):
                lines.append(f"| {name} | {_cells(m, COLUMNS)} | {m.get('refused', 0)} |")
    if report.get("per_object"):
        lines += _object_table(report["per_object"])
    if report.get("camera"):
        keys = (
            "moved",
            "still_right",
            "camera_deg_median",
            "camera_deg_p90",
            "camera_mm_median",
            "camera_mm_p90",
        )
        lines += [
            "\n### camera motion (errors over the moved cameras; mm at the object's centre)",
            "| method | moved | still right | rotation ° median | p90 | translation mm median | p90 |",
            "| --- " * 7 + "|",
        ]
        for name, m in report["camera"].items():
            lines.append(f"| {name} | {m['moved']} | {_cells(m, keys[1:])} |")
    if any(len(joints) > 1 for joints in report.get("per_joint", {}).values()):
        lines += [
            "\n### per joint (every sample that moves it)",
            "| method | joint | samples | "
            + " | ".join(HEADERS[k] for k in ARTICULATION_METRICS)
            + " | IoU median |",
            "| --- " * (len(ARTICULATION_METRICS) + 4) + "|",
        ]
        for name, joints in report["per_joint"].items():
            for k, m in joints.items():
                lines.append(
                    f"| {name} | {k} | {m['samples']} | {_cells(m, ARTICULATION_METRICS + ('iou_median',))} |"
                )
    return "\n".join(lines)


def _object_table(per_object: dict[str, dict]) -> list[str]:
    """One row per object: per method its moving-part EPE over the identity's, its median part
    IoU and its share of joints typed right."""
    methods = [k for k, m in next(iter(per_object.values())).items() if isinstance(m, dict)]
    methods = [k for k in methods if k not in ("identity", "iou_median")]
    cols = [f"{k} ×identity | {k} IoU median | {k} type right" for k in methods]
    lines = [
        "\n### per object",
        "| object | samples | " + " | ".join(cols) + " |",
        "| --- " * (2 + 3 * len(methods)) + "|",
    ]
    for obj, r in per_object.items():
        cells = []
        for k in methods:
            m = {"ratio": r[k].get("ratio"), "iou_median": r["iou_median"].get(k), "type": r[k].get("type")}
            cells.append(_cells(m, ("ratio", "iou_median", "type")))
        lines.append(f"| {obj} | {r['samples']} | " + " | ".join(cells) + " |")
    return lines


def markdown_table(title: str, rows: list[tuple[str, str, str]]) -> None:
    """Print a benchmark's table: measure, value, goal."""
    print(f"\n## {title}\n")
    print("| measure | value | goal |\n| --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")


# ---------------------------------------------------------------------------------------------
# the docs' tables, made from saved reports (partmotion-results)
# ---------------------------------------------------------------------------------------------
def cell(report: dict, method: str, metric: str = "ratio") -> str:
    """One set's metric of one method as a docs' table shows it: the moving-part EPE over the
    identity's to three decimals (and the refusals), other metrics to two; '-' where it has none."""
    m = report["overall"].get(method)
    if m is None or m.get(metric) is None:
        return "-"
    text = f"{m[metric]:.3f}" if metric == "ratio" else f"{m[metric]:.2f}"
    refused = m.get("refused", 0)
    return f"{text} ({refused} of {report['overall']['samples']} refused)" if refused else text


def _markdown(head: list[str], rows: list[list[str]]) -> str:
    """A markdown table of a header row and rows of cells."""
    lines = ["| " + " | ".join(head) + " |", "| --- " * len(head) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def grid_table(columns: list[str], rows: list[tuple[str, list[dict]]], method: str, metric: str) -> str:
    """A table of sets: a row per label, a cell per saved report (cell)."""
    return _markdown(
        ["set", *columns], [[label, *(cell(r, method, metric) for r in rs)] for label, rs in rows]
    )


def methods_table(methods: list[str], rows: list[tuple[str, dict]], metric: str) -> str:
    """A table of sets: a row per set, a cell per method (cell)."""
    return _markdown(
        ["set", *methods], [[label, *(cell(r, m, metric) for m in methods)] for label, r in rows]
    )


def objects_table(columns: list[tuple[str, dict]], method: str) -> str:
    """One row per object of the first report, a cell per report: the method's moving-part EPE over
    the identity's and, in brackets, its median part IoU; the last row over every object."""

    def one(r: dict) -> str:
        iou = r.get("iou_median", {}).get(method)
        ratio = r.get(method, {}).get("ratio")
        return "-" if ratio is None else f"{ratio:.2f}" + ("" if iou is None else f" ({iou:.2f})")

    rows = [
        [obj, *(one(r["per_object"][obj]) if obj in r.get("per_object", {}) else "-" for _, r in columns)]
        for obj in columns[0][1]["per_object"]
    ]
    rows.append(["every object", *(one(r["overall"]) for _, r in columns)])
    return _markdown(["object", *(c for c, _ in columns)], rows)


def camera_table(rows: list[tuple[str, dict]], method: str) -> str:
    """The camera motion a method found on each set's moved pairs against the truth."""
    head = ["set", "said moved", "rotation ° median / p90", "translation mm median / p90"]
    cells = []
    for label, r in rows:
        m = r.get("camera", {}).get(method, {})
        answered = r["overall"]["samples"] - r["overall"].get(method, {}).get("refused", 0)

        def pair(k: str) -> str:
            a, b = m.get(f"{k}_median"), m.get(f"{k}_p90")
            return "-" if a is None else f"{a:.2g} / {b:.2g}"

        cells.append([label, f"{m.get('moved', 0)} of {answered}", pair("camera_deg"), pair("camera_mm")])
    return _markdown(head, cells)


def _epe(m: dict | None) -> str:
    """A method's moving-part EPE ×100 and its multiple of the identity's, and its refusals."""
    if m is None or m.get("epe_moving") is None:
        return "-"
    refused = m.get("refused", 0)
    text = f"{m['epe_moving']:.2f} ({m['ratio']:.3f}×)"
    return text + (f", {refused} refused" if refused else "")


def categories_tables(report: dict, methods: list[str]) -> str:
    """Two tables of one set, a row per category and one over every sample: each method's
    moving-part EPE (its multiple of the identity's) beside the identity's; then its joints
    (median axis °, median pivot ×100, median slide °, mean part IoU, static EPE ×100, and the
    static clutter's EPE where the set has clutter)."""
    groups = [*report["per_category"].items(), ("**all**", report["overall"])]
    clutter = report["overall"]["identity"].get("epe_clutter") is not None
    keys = ("axis", "pivot", "slide", "iou", "epe_static") + (("epe_clutter",) if clutter else ())
    epe_rows, joint_rows = [], []
    for name, r in groups:
        label = f"{name} ({r['samples']})"
        epe_rows.append([label, *(_epe(r.get(m)) for m in methods)])
        epe_rows[-1].append(f"{r['identity']['epe_moving']:.2f}")
        joint_rows.append(
            [label, *(_cells(r[m], keys).replace(" | ", " / ") if m in r else "-" for m in methods)]
        )
    names = " / ".join(HEADERS[k] for k in keys)
    return "\n\n".join(
        [
            _markdown(["category", *methods, "identity"], epe_rows),
            _markdown(
                ["category", *(f"{m}: {names}" if i == 0 else m for i, m in enumerate(methods))], joint_rows
            ),
        ]
    )


def joints_table(report: dict, methods: list[str]) -> str:
    """A row per method and joint (every sample that moves it): median axis °, median pivot ×100,
    median slide °, mean and median part IoU, the share typed right."""
    keys = ("axis", "pivot", "slide", "iou", "iou_median", "type")
    rows = [
        [m, k, str(j["samples"]), *_cells(j, keys).split(" | ")]
        for m in methods
        for k, j in report.get("per_joint", {}).get(m, {}).items()
    ]
    return _markdown(
        ["method", "joint", "samples", "axis °", "pivot", "slide °", "IoU", "IoU median", "type right"], rows
    )
