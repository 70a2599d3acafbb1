"""No import cycle between the modules of a package (also none hidden behind TYPE_CHECKING)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import REPO

PACKAGES = [REPO / "ros2_ws/src/ilc_drivefile/ilc_drivefile", REPO / "ros2_ws/src/rig_sim/rig_sim",
            REPO / "ros2_ws/src/rig_contract/rig_contract"]


def module_graph(root: Path) -> dict[str, set[str]]:
    """module -> the package's modules it imports (a package's own submodules not counted for it)."""
    mods = {}
    for f in root.rglob("*.py"):
        name = ".".join(f.relative_to(root.parent).with_suffix("").parts)
        mods[name.removesuffix(".__init__")] = f
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        here = m.split(".") if f.name == "__init__.py" else m.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                base = ".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else [])) \
                    if node.level else (node.module or "")
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for n in names:
                while n and n not in mods:
                    n = n.rsplit(".", 1)[0] if "." in n else ""
                if n and n != m and not n.startswith(m + "."):
                    graph[m].add(n)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    state: dict[str, int] = {}

    def visit(u: str, path: list[str]) -> list[str]:
        state[u] = 1
        for v in sorted(graph[u]):
            if state.get(v) == 1:
                return path[path.index(v):] + [v]
            if v not in state:
                found = visit(v, path + [v])
                if found:
                    return found
        state[u] = 2
        return []

    for m in sorted(graph):
        if m not in state:
            found = visit(m, [m])
            if found:
                return found
    return []


@pytest.mark.parametrize("root", PACKAGES, ids=[p.name for p in PACKAGES])
def test_no_import_cycle(root):
    cycle = find_cycle(module_graph(root))
    assert not cycle, " -> ".join(cycle)
