"""The suite itself: test modules share helpers through conftest.py and tests/helpers/, never by
importing one another, and the fast tier (``scripts/test --fast``: not marked ``slow``) starts no
ROS process."""
from __future__ import annotations

import ast

from conftest import REPO

TESTS = REPO / "tests"


def _imports(path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_no_test_module_imports_another():
    modules = sorted(TESTS.glob("test_*.py")) + sorted((TESTS / "helpers").glob("*.py")) + [TESTS / "conftest.py"]
    assert len(modules) > 60
    offenders = {p.name: sorted(m for m in _imports(p) if m.startswith("test_")) for p in modules}
    assert not {k: v for k, v in offenders.items() if v}, offenders
