"""Bad parameters and bad output locations given to the real iterate executable: one line on
stderr naming the parameter or path, the README's exit code, nothing written."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from conftest import env as _env, executable, next_domain_id

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)


def _iterate(args: list[str], timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([executable("ilc_drivefile", "iterate"), "--ros-args", *args], env=_env(next_domain_id()),
                          capture_output=True, text=True, timeout=timeout)


def _error_line(out: subprocess.CompletedProcess) -> str:
    text = out.stdout + out.stderr
    assert "Traceback" not in text, text
    errors = [ln for ln in out.stderr.splitlines() if ln.startswith("iterate: error:")]
    assert len(errors) == 1, text
    return errors[0]


PARAMS = [
    ("seed:=-1", 2, "parameter seed"),
    ("gain:=nan", 2, "parameter gain"),
    ("tolerance_pct:=inf", 2, "parameter tolerance_pct"),
    ("rig_timeout_s:=nan", 2, "parameter rig_timeout_s"),
    ("identification_level:=inf", 2, "parameter identification_level"),
    ("identification_level:=50.0", 2, "parameter identification_level"),
    ("max_iterations:=5.5", 2, "parameter max_iterations"),
    ("band_low_hz:=20.0", 2, "parameter band_high_hz"),     # 20 .. 50 is fine; made invalid below
    ("method:=newton", 2, "parameter method"),
]


@pytest.mark.parametrize("param,code,words", PARAMS, ids=[p for p, _, _ in PARAMS])
def test_a_bad_parameter_is_refused_before_anything_is_made(tmp_path: Path, param, code, words):
    extra = ["-p", "band_high_hz:=10.0"] if param.startswith("band_low_hz") else []
    out = _iterate(["-p", param, *extra, "-p", f"output_dir:={tmp_path / 'runs'}"])
    assert out.returncode == code, out.stdout + out.stderr
    assert words in _error_line(out)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("param", ["gain:=1", "tolerance_pct:=2", "max_iterations:=5.0", "identification_s:=32"])
def test_an_integer_for_a_float_is_that_float(tmp_path: Path, param):
    """Accepted: the run then fails only because there is no rig (exit 3), not on the parameter."""
    out = _iterate(["-p", param, "-p", "rig_timeout_s:=1.0", "-p", f"output_dir:={tmp_path / 'runs'}"])
    assert out.returncode == 3, out.stdout + out.stderr
    assert "no rig" in _error_line(out)
    assert not (tmp_path / "runs").exists()


def _outputs(tmp_path: Path) -> dict[str, Path]:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    return {"a file": a_file, "under a file": a_file / "runs"}


@pytest.mark.parametrize("where", ["a file", "under a file"])
def test_an_output_dir_that_cannot_be_a_directory_exits_4(tmp_path: Path, where):
    path = _outputs(tmp_path)[where]
    out = _iterate(["-p", f"output_dir:={path}", "-p", "rig_timeout_s:=1.0"])
    assert out.returncode == 4, out.stdout + out.stderr
    line = _error_line(out)
    assert "output_dir" in line and str(tmp_path / "a_file") in line


def test_a_read_only_output_dir_exits_4(tmp_path: Path):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("needs root and mount to make a read-only file system (root ignores file modes)")
    try:
        out = _iterate(["-p", f"output_dir:={mnt / 'runs'}", "-p", "rig_timeout_s:=1.0"])
        assert out.returncode == 4, out.stdout + out.stderr
        assert "not writable" in _error_line(out)
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
