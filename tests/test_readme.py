"""The README and the code agree: every parameter of iterate and rig_sim with its default, and
the exit codes."""
from __future__ import annotations

import re

from conftest import REPO

README = (REPO / "README.md").read_text(encoding="utf-8")


def _table_after(heading: str) -> dict[str, str]:
    """``{name: default}`` of the first parameter table after ``heading``."""
    lines = README.split(heading, 1)[1].splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("| parameter |"))
    out: dict[str, str] = {}
    for ln in lines[first + 2:]:
        if not ln.startswith("|"):
            break
        m = re.match(r"^\| `([a-z_]+)` \| `(.*?)` \|", ln)
        assert m, ln
        out[m.group(1)] = m.group(2)
    return out


def _fmt(v) -> str:
    return f'"{v}"' if isinstance(v, str) else repr(v)


def test_iterates_parameter_table_is_the_code_s():
    from ilc_drivefile.parameters import PARAMETERS
    table = _table_after("### `ros2 run ilc_drivefile iterate`")
    assert list(table) == [p.name for p in PARAMETERS]
    assert table == {p.name: _fmt(p.default) for p in PARAMETERS}


def test_rig_sims_parameter_table_is_the_code_s():
    from rig_sim.node_params import PARAMETERS
    table = _table_after("### `ros2 run rig_sim rig_sim`")
    assert table == {p.name: _fmt(p.default) for p in PARAMETERS}


def test_the_exit_codes_are_the_code_s():
    from ilc_drivefile.iterate import ExitCode
    section = README.split("#### Exit status", 1)[1].split("\n\n", 2)[1]
    codes = {int(c) for c in re.findall(r"^\| (\d+)(?: / (\d+))? \|", section, re.MULTILINE) for c in c if c}
    assert codes == {int(c) for c in ExitCode}
