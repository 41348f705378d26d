"""The front door: the README's Python block runs against the shipped checkpoint, its quick start
has both commands, it stays short, and every relative link of the README and docs/ resolves."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
README_LINES = 250


def test_the_readme_python_block_runs(capsys):
    (block,) = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    exec(compile(block, str(README), "exec"), {"__name__": "readme"})
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 and lines[0].startswith("revolute"), lines


def test_the_readme_is_short_and_starts_with_demo_and_test():
    text = README.read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    assert "make demo" in quick and "make test" in quick
    assert len(text.splitlines()) <= README_LINES


def test_every_relative_link_resolves():
    broken = []
    for page in [README, *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if not re.match(r"[a-z]+:", target) and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, broken


def _pages():
    return [README, *sorted(p for p in (ROOT / "docs").glob("*.md") if p.name != "journal.md")]


def test_the_pages_describe_what_is_and_name_a_commit_once_at_most():
    """History (what was tried, commits by the dozen) lives in docs/journal.md."""
    commit = re.compile(r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b")
    for page in _pages():
        lines = page.read_text().splitlines()
        named = [line for line in lines if commit.search(line)]
        assert len(named) <= 1, f"{page.name} names commits on {len(named)} lines"
        history = [line for line in lines if re.search(r"\btried\b|not kept", line, re.I)]
        assert not history, f"{page.name}: {history[0]}"


def test_the_results_tables_are_written_from_the_saved_evaluations():
    from partmotion_core.apps.results import tables

    assert tables(check=True) == 0
