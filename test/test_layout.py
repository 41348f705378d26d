"""The layout's promises: the torch library imports nothing of the ROS side, and the tree is lint-clean."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Every module of partmotion_core imported with partmotion_ros (and rclpy) made unimportable.
ISOLATED = """
import importlib, pkgutil, sys
class Refuse:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("partmotion_ros", "rclpy", "partmotion"):
            raise ImportError(f"partmotion_core imported {name}")
sys.meta_path.insert(0, Refuse())
import partmotion_core
for m in pkgutil.walk_packages(partmotion_core.__path__, "partmotion_core."):
    importlib.import_module(m.name)
print("ok")
"""


def test_the_core_imports_nothing_from_the_ros_side():
    r = subprocess.run([sys.executable, "-c", ISOLATED], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
    # imports inside functions too, which importing the modules does not run
    for path in sorted((ROOT / "partmotion_core").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            ros = [n for n in names if n.split(".")[0] in ("partmotion_ros", "rclpy", "partmotion")]
            assert not ros, f"{path.relative_to(ROOT)}:{node.lineno} imports {ros[0]}"


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every module a file imports, top level or inside functions, with its line."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.lineno, node.module or ""))
    return out


def test_the_ros_side_imports_nothing_of_the_applications():
    """The node and its tools use the library (the report module included), never the command lines."""
    found = [
        f"{path.relative_to(ROOT)}:{line} imports {name}"
        for path in sorted((ROOT / "partmotion_ros").rglob("*.py"))
        for line, name in _imports(path)
        if name.startswith("partmotion_core.apps")
    ]
    assert not found, found


def test_the_tree_is_lint_clean():
    ruff = Path(sys.executable).with_name("ruff")
    for args in (["check"], ["format", "--check"]):
        r = subprocess.run([str(ruff), *args, "."], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-1000:]


def _functions(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            yield node, node.end_lineno - node.lineno + 1


def test_the_tree_reads_in_short_functions():
    """No function of partmotion_core or partmotion_ros over 60 lines; the node's constructor
    within 40."""
    long = [
        f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name} ({lines} lines)"
        for package in ("partmotion_core", "partmotion_ros")
        for path in sorted((ROOT / package).rglob("*.py"))
        for fn, lines in _functions(path)
        if lines > 60
    ]
    assert not long, long
    tree = ast.parse((ROOT / "partmotion_ros/node.py").read_text())
    (node_class,) = [c for c in tree.body if isinstance(c, ast.ClassDef) and c.name == "PartMotionNode"]
    (init,) = [f for f in node_class.body if isinstance(f, ast.FunctionDef) and f.name == "__init__"]
    assert init.end_lineno - init.lineno + 1 <= 40


# calls whose results are lists or arrays: reading one item of those is no tuple read by position
LISTS = {"splitlines", "split", "rsplit", "predict", "get_last_lr", "flatnonzero", "sorted", "loads"}


def test_no_result_is_read_by_position():
    """A function's several results are unpacked or named, never read by position (`f(...)[0]`),
    in either package."""
    found = []
    for package in ("partmotion_core", "partmotion_ros"):
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if not (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Call)):
                    continue
                if not (isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, int)):
                    continue
                func = node.value.func
                name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
                if name not in LISTS:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {ast.unparse(node)[:80]}")
    assert not found, found


def _module_graph() -> dict[str, set[str]]:
    """Each module of both packages and the modules of both packages it imports when it runs (a
    package's `__init__` as the package's name; `from a import b` as a.b where b is a module)."""
    paths = {}
    for pkg in ("partmotion_core", "partmotion_ros"):
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            paths[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for name, path in paths.items():
        tree, found = ast.parse(path.read_text()), set()
        # names for type hints only (`if TYPE_CHECKING:`) are not imported when the module runs
        hints = {
            id(n)
            for block in ast.walk(tree)
            if isinstance(block, ast.If) and getattr(block.test, "id", None) == "TYPE_CHECKING"
            for n in ast.walk(block)
        }
        for node in ast.walk(tree):
            if id(node) in hints:
                continue
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
        graph[name] = {m for m in found if m in paths and m != name}
    return graph


def test_no_module_imports_itself_through_others():
    """Imports run one way: no circle of modules (a package importing its own modules is no circle,
    its modules importing the package's names from it would be)."""
    graph = _module_graph()

    def reaches(start: str, goal: str) -> bool:
        seen, todo = set(), [start]
        while todo:
            m = todo.pop()
            if m == goal:
                return True
            if m not in seen:
                seen.add(m)
                todo += graph[m]
        return False

    circles = sorted(
        f"{a} -> {b}"
        for a, deps in graph.items()
        for b in deps
        if not b.startswith(a + ".") and reaches(b, a)
    )
    assert not circles, circles
