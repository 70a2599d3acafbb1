"""The book builds: ``mkdocs build --strict`` with every page of docs/ in the nav, no broken link
or anchor, no nav entry without a page (mkdocs.yml's ``validation``)."""
from __future__ import annotations

import re
import subprocess
import sys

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
