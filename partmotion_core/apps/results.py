"""partmotion-results: the docs' results tables, made from saved evaluations.

  partmotion-results measure [SET ...]   # make each set's data and evaluate it (docs/results/sets.toml)
  partmotion-results tables [--check]    # write the pages' tables from docs/results/evaluations/

Every set the docs report is named in `docs/results/sets.toml` with the arguments of its
`partmotion-data generate` and its `partmotion-eval`; `measure` runs them and keeps the report
(with the code's commit and the checkpoint it ran) as `docs/results/evaluations/SET.json`. A page
asks for a table in a comment, and `tables` writes it below, up to `<!-- end results -->`:

  <!-- results: grid hybrid ratio          a table of sets: a row per line, a cell per set
  columns: camera still | camera moved
  doors, whole: doors_one_whole_still doors_one_whole_moved -->
  <!-- results: objects hybrid             a row per object, a column per set
  columns: one joint | every joint
  sets: kitchen_one_whole kitchen_all_whole -->
  <!-- results: camera hybrid              the camera motion found, a row per set
  doors, whole: doors_one_whole_moved -->
  <!-- results: methods ratio hybrid model   a row per set, a cell per method
  doors, whole: doors_one_whole_still -->   (or `methods: hybrid | told-pose floor` for names with spaces)
  <!-- results: categories hybrid model      a row per category of one set: EPE, then the joints
  sets: real_one -->
  <!-- results: joints hybrid model          a row per method and joint of one set
  sets: real_all -->
  <!-- results: provenance -->             the code and checkpoint of the page's tables, once
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

from partmotion_core.provenance import ROOT
from partmotion_core.report import (
    camera_table,
    categories_tables,
    grid_table,
    joints_table,
    methods_table,
    objects_table,
)

RESULTS = ROOT / "docs" / "results"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
END = "<!-- end results -->"
BLOCK = re.compile(r"<!-- results: (?P<spec>.*?)-->\n(?P<body>.*?)" + re.escape(END), re.S)


def _lines(spec: str) -> tuple[list[str], dict[str, str], list[tuple[str, str]]]:
    """A block's head words, its `columns:`/`sets:` lines and its rows ('label: sets')."""
    head, *rest = [line.strip() for line in spec.strip().splitlines()]
    keys, rows = {}, []
    for line in rest:
        label, _, value = line.rpartition(":")
        if label in ("columns", "sets", "methods"):
            keys[label] = value.strip()
        else:
            rows.append((label.strip(), value.strip()))
    return head.split(), keys, rows


def _table(spec: str, load) -> str:
    """The markdown a block's spec asks for (module docstring); ValueError for a spec it cannot read."""
    words, keys, rows = _lines(spec)
    kind, method = words[0], words[1] if len(words) > 1 else "hybrid"
    if kind == "grid":
        columns = [c.strip() for c in keys.get("columns", "").split("|")]
        metric = words[2] if len(words) > 2 else "ratio"
        table = [(label, [load(s) for s in sets.split()]) for label, sets in rows]
        if any(len(r) != len(columns) for _, r in table):
            raise ValueError(f"a row of '{spec.splitlines()[0]}' has not one set per column")
        return grid_table(columns, table, method, metric)
    if kind == "objects":
        columns = [c.strip() for c in keys.get("columns", "").split("|")]
        sets = keys.get("sets", "").split()
        if len(sets) != len(columns):
            raise ValueError(f"'{spec.splitlines()[0]}' needs one set per column")
        return objects_table([(c, load(s)) for c, s in zip(columns, sets)], method)
    if kind == "camera":
        return camera_table([(label, load(s)) for label, s in rows], method)
    if kind == "methods":  # methods METRIC METHOD... (or a `methods:` line, for names with spaces)
        methods = [m.strip() for m in keys["methods"].split("|")] if "methods" in keys else words[2:]
        return methods_table(methods, [(label, load(s)) for label, s in rows], words[1])
    if kind in ("categories", "joints"):  # categories METHOD... / sets: SET
        sets = keys.get("sets", "").split()
        if len(sets) != 1:
            raise ValueError(f"'{spec.splitlines()[0]}' needs one set")
        return (categories_tables if kind == "categories" else joints_table)(load(sets[0]), words[1:])
    raise ValueError(
        f"unknown table kind '{kind}' (grid, objects, camera, methods, categories, joints, provenance)"
    )


def render(text: str, evaluations: Path) -> str:
    """A page with every block's table written from the saved evaluations; ValueError where a
    block names a set with no saved evaluation."""
    used: dict[str, dict] = {}

    def load(name: str) -> dict:
        if name not in used:
            path = evaluations / f"{name}.json"
            if not path.is_file():
                raise ValueError(f"no saved evaluation {path.name}: run partmotion-results measure {name}")
            used[name] = json.loads(path.read_text())
        return used[name]

    def fill(m: re.Match) -> str:
        spec = m.group("spec")
        body = None if spec.strip() == "provenance" else _table(spec, load)
        return f"<!-- results: {spec}-->\n{'{provenance}' if body is None else body}\n{END}"

    out = BLOCK.sub(fill, text)
    if "{provenance}" in out:
        made = sorted({(r["provenance"]["code"], r["provenance"]["checkpoint"]) for r in used.values()})
        line = "; ".join(f"the code of {code} with {ckpt}" for code, ckpt in made)
        out = out.replace(
            "{provenance}", f"The tables on this page were measured by {line} (`partmotion-results`)."
        )
    return out


def tables(check: bool, evaluations: Path = RESULTS / "evaluations") -> int:
    stale = []
    for page in PAGES:
        text = page.read_text()
        new = render(text, evaluations)
        if new != text:
            stale.append(page.relative_to(ROOT))
            if not check:
                page.write_text(new)
    if check and stale:
        print(
            f"partmotion-results: stale tables in {', '.join(map(str, stale))}: run partmotion-results tables"
        )
        return 1
    for page in stale:
        print(f"wrote {page}")
    return 0


@dataclass(frozen=True)
class PlannedSet:
    """One set of docs/results/sets.toml as commands: the set whose data it evaluates, that data's
    `partmotion-data generate` arguments and its `partmotion-eval` arguments."""

    data: str
    generate: list[str]
    evaluate: list[str]


def planned_sets(objects: Path) -> dict[str, PlannedSet]:
    """Every set of docs/results/sets.toml, its object groups as URDFs under objects."""
    plan = tomllib.loads((RESULTS / "sets.toml").read_text())
    groups = {k: " ".join(str(objects / o / "mobility.urdf") for o in v) for k, v in plan["objects"].items()}
    out = {}
    for name, s in plan["sets"].items():
        data = s.get("data", name)
        generate = plan["sets"][data]["generate"].format(**groups).split()
        out[name] = PlannedSet(data, generate, s["evaluate"].split())
    return out


def measure(names: list[str], work: Path, objects: Path) -> int:
    """Each named set (every set if none): its data made under work (once), then evaluated."""
    from partmotion_core.apps.evaluate import main as evaluate
    from partmotion_core.data.cli import main as generate

    plan = planned_sets(objects)
    unknown = sorted(set(names) - set(plan))
    if unknown:
        raise ValueError(f"no set named {', '.join(unknown)} in docs/results/sets.toml")
    for name in names or list(plan):
        s = plan[name]
        data = work / s.data
        if not (data / "manifest.json").is_file():
            if generate(["generate", "--out", str(data), *s.generate]) != 0:
                raise ValueError(f"making the data of {s.data} failed")
        out = RESULTS / "evaluations" / f"{name}.json"
        if evaluate(["--data", str(data), "--out", str(out), *s.evaluate]) != 0:
            raise ValueError(f"evaluating {name} failed")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="partmotion-results", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("measure", help="make and evaluate the sets of docs/results/sets.toml")
    m.add_argument("sets", nargs="*", help="the sets to measure (default: every set)")
    m.add_argument("--work", type=Path, default=Path("out/results"), help="where the sets' data is made")
    m.add_argument("--objects", type=Path, default=Path("../shared/real_objects"), help="the real objects")
    t = sub.add_parser("tables", help="write the pages' tables from docs/results/evaluations")
    t.add_argument("--check", action="store_true", help="only say whether a page's tables are stale")
    args = p.parse_args(argv)
    try:
        if args.command == "measure":
            return measure(args.sets, args.work, args.objects)
        return tables(args.check)
    except ValueError as e:
        print(f"partmotion-results: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
