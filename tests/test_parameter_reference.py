"""docs/parameters.md is what the code's parameter tables make, and states every parameter of
iterate and rig_sim with its default."""
from __future__ import annotations

import re
import sys

from conftest import REPO

if str(REPO / "scripts") not in sys.path:
    sys.path.insert(0, str(REPO / "scripts"))

import parameter_reference  # noqa: E402  (scripts/, not the package)

PAGE = (REPO / "docs" / "parameters.md").read_text(encoding="utf-8")


def _rows(section: str) -> dict[str, str]:
    """``{name: default}`` of the table under ``## section``."""
    body = PAGE.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| `([a-z_]+)` \| [^|]+ \| `(.*?)` \|", body, re.M)}


def test_the_page_is_what_the_parameter_tables_make():
    assert PAGE == parameter_reference.reference(), \
        "docs/parameters.md differs from the code's parameter tables: run scripts/make_parameter_reference"


def test_every_iterate_parameter_is_on_the_page_with_its_default():
    from ilc_drivefile.parameters import PARAMETERS
    rows = _rows("iterate")
    assert list(rows) == [p.name for p in PARAMETERS]
    assert rows == {p.name: parameter_reference.plain(p.default) for p in PARAMETERS}


def test_every_rig_sim_parameter_is_on_the_page_with_its_default():
    from rig_sim.node_params import PARAMETERS
    rows = _rows("rig_sim")
    assert list(rows) == [p.name for p in PARAMETERS]
    assert rows == {p.name: parameter_reference.plain(p.default) for p in PARAMETERS}


def test_every_see_also_names_a_parameter_and_a_page_that_exists():
    from ilc_drivefile.parameters import PARAMETER_TABLE
    from rig_sim.node_params import PARAMETERS
    for table, names in ((parameter_reference.SEE_ALSO, set(PARAMETER_TABLE)),
                         (parameter_reference.RIG_SIM_SEE_ALSO, {p.name for p in PARAMETERS})):
        assert set(table) <= names, set(table) - names
        for link in table.values():
            assert (REPO / "docs" / link.split("#")[0]).is_file(), link
