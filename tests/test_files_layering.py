"""The file layer's shape: import layers without cycles, no function-local imports, size limits.

records (and atomic) at the bottom; rpc3_header < rpc3_write < rpc3 on one side, csv_lines <
csv_parse < csvio on the other, neither importing the other; files (and targets) on top.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CORE = REPO / "ros2_ws" / "src" / "ilc_drivefile" / "ilc_drivefile" / "core"
PKG_SRC = REPO / "ros2_ws" / "src" / "ilc_drivefile"

#: module -> the file-layer modules it may import
ALLOWED = {
    "records": set(),
    "atomic": set(),
    "rpc3_header": {"records"},
    "rpc3_write": {"records", "atomic", "rpc3_header"},
    "rpc3": {"records", "rpc3_header", "rpc3_write"},
    "csv_lines": {"records"},
    "csv_parse": {"records", "csv_lines"},
    "csvio": {"records", "atomic", "csv_lines", "csv_parse"},
    "files": {"records", "rpc3", "csvio"},
    "targets": {"records", "rpc3"},
}
SCRIPTS = [REPO / "scripts" / "road_target.py", REPO / "scripts" / "vehicle_target.py",
           REPO / "scripts" / "make_default_target", REPO / "scripts" / "example_set.py",
           REPO / "scripts" / "make_example_set", REPO / "scripts" / "benchmark_files"]


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def core_imports(name: str) -> set[str]:
    """Modules of ilc_drivefile.core that module ``name`` imports (relative or absolute)."""
    found: set[str] = set()
    for node in ast.walk(_tree(CORE / f"{name}.py")):
        if isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level == 1 and module:
                found.add(module.split(".")[0])
            elif node.level == 1:
                found.update(a.name for a in node.names)
            elif module.startswith("ilc_drivefile.core."):
                found.add(module.split(".")[2])
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[2] for a in node.names if a.name.startswith("ilc_drivefile.core."))
    return found


def test_import_graph_follows_the_layers():
    graph = {name: core_imports(name) for name in ALLOWED}
    for name, deps in graph.items():
        assert deps <= ALLOWED[name], f"{name} imports {sorted(deps - ALLOWED[name])}"
    # and so there is no cycle: a topological order exists
    done: list[str] = []
    pending = dict(graph)
    while pending:
        ready = [n for n, deps in pending.items() if deps <= set(done)]
        assert ready, f"import cycle among {sorted(pending)}"
        done += ready
        for n in ready:
            del pending[n]


def test_every_file_module_is_placed_in_the_layers():
    assert {p.stem for p in CORE.glob("*.py") if p.stem.startswith(("rpc3", "csv"))} <= set(ALLOWED)


@pytest.mark.parametrize("name", sorted(ALLOWED))
def test_no_function_local_imports(name):
    tree = _tree(CORE / f"{name}.py")
    top = set(map(id, tree.body))
    local = [n.lineno for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) and id(n) not in top]
    assert not local, f"{name}.py imports inside functions at lines {local}"


@pytest.mark.parametrize("name", sorted(ALLOWED))
def test_each_module_imports_alone_in_a_fresh_interpreter(name):
    code = (f"import sys; import ilc_drivefile.core.{name}; "
            "print('scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(PKG_SRC), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False", f"importing {name} imports scipy"


def test_targets_keeps_only_the_loaders():
    names = {n.name for n in _tree(CORE / "targets.py").body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    assert names == {"default_target", "full_vehicle_target", "default_target_for"}


def _functions(tree: ast.AST) -> list[ast.AST]:
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


@pytest.mark.parametrize("path", [CORE / f"{n}.py" for n in sorted(ALLOWED)] + SCRIPTS,
                         ids=lambda p: p.name)
def test_size_limits_and_docstrings(path):
    text = path.read_text()
    tree = _tree(path)
    assert len(text.splitlines()) <= 500
    doc = ast.get_docstring(tree)
    assert doc and doc.splitlines()[0].strip(), f"{path.name}: no module docstring"
    for node in _functions(tree):
        assert node.end_lineno - node.lineno + 1 <= 80, f"{path.name}: {node.name} is over 80 lines"
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            assert node.end_lineno - node.lineno + 1 <= 300, f"{path.name}: class {node.name} is over 300 lines"
