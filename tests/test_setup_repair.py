"""The set-up's repair of the ROS wheels' exported CMake include paths: right and idempotent."""
from __future__ import annotations

import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy

import pytest

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "repair_wheel_cmake.py"
BROKEN = ('set_target_properties(std_msgs::std_msgs__rosidl_generator_py PROPERTIES\n'
          '  INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp311-cp311/include/python3.11;'
          '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"\n)\n')


def _run(prefix: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), str(prefix)], capture_output=True, text=True)


def test_repair_rewrites_builder_paths_and_is_idempotent(tmp_path):
    f = tmp_path / "share" / "std_msgs" / "cmake" / "export_std_msgs__rosidl_generator_pyExport.cmake"
    f.parent.mkdir(parents=True)
    f.write_text(BROKEN)
    first = _run(tmp_path)
    assert first.returncode == 0 and "repaired the include paths of 1" in first.stdout
    text = f.read_text()
    assert "/opt/python" not in text
    assert sysconfig.get_paths()["include"] in text and numpy.get_include() in text
    second = _run(tmp_path)
    assert second.returncode == 0 and second.stdout == ""      # nothing left to repair
    assert f.read_text() == text


def test_repair_refuses_an_unknown_builder_path(tmp_path):
    f = tmp_path / "share" / "x" / "cmake" / "xExport.cmake"
    f.parent.mkdir(parents=True)
    f.write_text('INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp312-cp312/somewhere/else"\n')
    out = _run(tmp_path)
    assert out.returncode == 1 and "unrecognised builder path" in out.stderr
    assert "/opt/python" in f.read_text()                       # left as it was
