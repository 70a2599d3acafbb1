"""Every file of the bad-input corpus, given to iterate as target_file: one error line naming
the file and the field, exit status 2, nothing played and no run directory written."""
from __future__ import annotations

import io

import pytest
from rclpy.parameter import Parameter

from test_bad_input import CORPUS


@pytest.fixture(scope="module")
def harness():
    from conftest import RosHarness
    h = RosHarness()
    try:
        yield h
    finally:
        h.close()


@pytest.mark.parametrize("name,content,field", CORPUS, ids=[c[0] for c in CORPUS])
def test_iterate_refuses_the_bad_target(harness, tmp_path, name, content, field):
    from ilc_drivefile.iterate import EXIT_BAD_INPUT, run_iterate
    from ilc_drivefile.node import IlcNode

    path = tmp_path / name
    path.write_bytes(content)
    out_dir = tmp_path / "runs"
    node = IlcNode(context=harness.context, parameter_overrides=[
        Parameter("target_file", value=str(path)), Parameter("output_dir", value=str(out_dir)),
        Parameter("rig_timeout_s", value=0.1)])
    try:
        out, err = io.StringIO(), io.StringIO()
        assert run_iterate(node, out, err=err) == EXIT_BAD_INPUT
        assert out.getvalue() == ""
        lines = err.getvalue().splitlines()
        assert len(lines) == 1, lines
        assert lines[0].startswith(f"iterate: error: {path}: {field}"), lines[0]
        assert not out_dir.exists()
    finally:
        node.destroy_node()
