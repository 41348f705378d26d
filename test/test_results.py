"""partmotion-results writes a page's tables from saved evaluations, and says which set is missing."""

import json

import pytest

from partmotion_core.apps.results import render

PAGE = """Before.
<!-- results: grid hybrid ratio
columns: still | moved
doors: a b -->
stale text
<!-- end results -->
<!-- results: provenance -->
<!-- end results -->
After.
"""


def report(ratio: float, refused: int = 0) -> dict:
    made = {"code": "abc1234", "checkpoint": "d.pt (0)"}
    return {"overall": {"hybrid": {"ratio": ratio, "refused": refused}, "samples": 4}, "provenance": made}


def test_a_block_is_written_from_its_sets_and_a_missing_set_is_named(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps(report(0.1234)))
    (tmp_path / "b.json").write_text(json.dumps(report(0.5, refused=1)))
    out = render(PAGE, tmp_path)
    assert "| doors | 0.123 | 0.500 (1 of 4 refused) |" in out and "stale text" not in out
    assert "the code of abc1234 with d.pt (0)" in out
    assert out.startswith("Before.") and out.endswith("After.\n") and render(out, tmp_path) == out
    (tmp_path / "b.json").unlink()
    with pytest.raises(ValueError, match="no saved evaluation b.json"):
        render(PAGE, tmp_path)


def test_every_set_of_the_plan_is_a_valid_pair_of_commands():
    from partmotion_core.apps.evaluate import _check
    from partmotion_core.apps.evaluate import _parser as eval_parser
    from partmotion_core.apps.results import ROOT, planned_sets
    from partmotion_core.data.cli import _check_generate
    from partmotion_core.data.cli import _parser as data_parser

    for s in planned_sets(ROOT.parent / "shared" / "real_objects").values():
        _check_generate(data_parser().parse_args(["generate", "--out", "x", *s.generate]))
        _check(eval_parser().parse_args(["--data", "x", *s.evaluate]))


def test_a_methods_block_gives_a_cell_per_method(tmp_path):
    r = report(0.2)
    r["overall"]["model"] = {"ratio": 0.9, "refused": 0}
    (tmp_path / "a.json").write_text(json.dumps(r))
    out = render("<!-- results: methods ratio hybrid model\ndoors: a -->\n<!-- end results -->\n", tmp_path)
    assert "| set | hybrid | model |" in out and "| doors | 0.200 | 0.900 |" in out
    spaced = render(
        "<!-- results: methods ratio\nmethods: hybrid | a floor\ndoors: a -->\n<!-- end results -->\n",
        tmp_path,
    )
    assert "| set | hybrid | a floor |" in spaced and "| doors | 0.200 | - |" in spaced


def test_a_categories_block_gives_a_row_per_category_and_one_over_all(tmp_path):
    m = {
        "epe_moving": 1.0,
        "ratio": 0.1,
        "refused": 0,
        "axis": 0.5,
        "pivot": 0.2,
        "iou": 0.9,
        "epe_static": 0.1,
    }
    ident = {"epe_moving": 10.0, "ratio": 1.0, "epe_clutter": None}
    group = {"hybrid": m, "identity": ident, "samples": 3}
    r = {"per_category": {"door": group}, "overall": group | {"samples": 3}, "provenance": {}}
    (tmp_path / "a.json").write_text(json.dumps(r))
    out = render("<!-- results: categories hybrid model\nsets: a -->\n<!-- end results -->\n", tmp_path)
    assert "| door (3) | 1.00 (0.100×) | - | 10.00 |" in out and "| **all** (3) |" in out
    assert "| door (3) | 0.50 / 0.20 / - / 0.90 / 0.10 | - |" in out
