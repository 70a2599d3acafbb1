"""The README and the code agree: the parameters it lists with their defaults, the exit codes, the
files it links to; and it stays a README (at most 300 lines). Every parameter is in the generated
docs/parameters.md (tests/test_parameter_reference.py)."""
from __future__ import annotations

import re
import sys

from conftest import REPO

if str(REPO / "scripts") not in sys.path:
    sys.path.insert(0, str(REPO / "scripts"))

from parameter_reference import plain  # noqa: E402  (scripts/, not the package)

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


def test_the_parameters_the_readme_lists_are_iterates_with_their_defaults():
    from ilc_drivefile.parameters import PARAMETER_TABLE
    table = _table_after("## Parameters")
    assert len(table) >= 10
    assert set(table) <= set(PARAMETER_TABLE), set(table) - set(PARAMETER_TABLE)
    assert table == {name: plain(PARAMETER_TABLE[name].default) for name in table}
    order = list(PARAMETER_TABLE)
    assert sorted(table, key=order.index) == list(table), "listed in the code's order"


def test_the_exit_codes_are_the_code_s():
    from ilc_drivefile.iterate import ExitCode
    section = README.split("## Exit status", 1)[1].split("\n\n", 2)[1]
    codes = {int(c) for c in re.findall(r"^\| (\d+)(?: / (\d+))? \|", section, re.MULTILINE) for c in c if c}
    assert codes == {int(c) for c in ExitCode}


def test_every_file_the_readme_links_to_exists():
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    local = [ln for ln in links if "://" not in ln]
    assert len(local) >= 10
    missing = [ln for ln in local if not (REPO / ln).exists()]
    assert not missing, missing


def test_the_readme_is_a_readme():
    assert len(README.splitlines()) <= 300
    assert not re.search(r"session [0-9]", README, re.IGNORECASE)
