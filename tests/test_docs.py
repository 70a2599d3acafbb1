"""The book builds: ``mkdocs build --strict`` with every page of docs/ in the nav, no broken link
or anchor, no nav entry without a page (mkdocs.yml's ``validation``)."""
from __future__ import annotations

import re
import subprocess
import sys

import pytest

from conftest import REPO


def test_the_book_builds_strictly(tmp_path):
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
                          str(REPO / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
                         capture_output=True, text=True, timeout=120)
    warnings = [ln for ln in out.stderr.splitlines() if not ln.startswith("INFO")]
    assert out.returncode == 0, "\n".join(warnings) or out.stderr
    assert not warnings, warnings
    assert (tmp_path / "site" / "index.html").is_file()


def test_every_page_is_in_the_nav():
    """mkdocs warns about a page left out of the nav; this says which, without building."""
    nav = set(re.findall(r":\s*([\w/.-]+\.md)\s*$", (REPO / "mkdocs.yml").read_text(encoding="utf-8"), re.M))
    pages = {str(p.relative_to(REPO / "docs")) for p in (REPO / "docs").rglob("*.md")}
    assert pages == nav, (pages - nav, nav - pages)


def test_every_module_is_in_the_architecture_page():
    """docs/architecture.md names every module of the three Python packages (a new module gets its line)."""
    text = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    src = REPO / "ros2_ws" / "src"
    modules = [p for pkg in ("ilc_drivefile/ilc_drivefile", "rig_sim/rig_sim", "rig_contract/rig_contract")
               for p in (src / pkg).rglob("*.py") if p.name != "__init__.py"]
    assert len(modules) > 50
    missing = [str(p.relative_to(src)) for p in modules if f"{p.name}`" not in text and f"`{p.stem}`" not in text
               and f"{p.stem}.py" not in text]
    assert not missing, missing


def test_the_campaign_package_lists_every_module():
    import ilc_drivefile.core.campaign as campaign
    here = REPO / "ros2_ws" / "src" / "ilc_drivefile" / "ilc_drivefile" / "core" / "campaign"
    names = [p.stem for p in here.glob("*.py") if p.name != "__init__.py"] + ["shapers"]
    missing = [n for n in names if f":mod:`.{n}`" not in campaign.__doc__]
    assert not missing, missing


def test_no_document_or_source_speaks_of_development_sessions():
    """The tracked tree describes the product, not how it was made: no 'session N' anywhere."""
    out = subprocess.run(["git", "grep", "-n", "-i", "-E", "session [0-9]"], cwd=REPO, capture_output=True,
                         text=True)
    if out.returncode not in (0, 1):
        pytest.skip(f"not a git checkout: {out.stderr.strip()}")
    assert out.stdout == "", out.stdout
