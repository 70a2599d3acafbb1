"""Every file of the bad-input corpus (tests/helpers/corpus.py) given to iterate as target_file, at
iterate's layer: exit status 2, one error line naming the file and no traceback, nothing on stdout,
no run directory, and the rig never asked for (the target is read before the rig is looked for).
What the line says about the field is the readers' (tests/test_bad_input.py)."""
from __future__ import annotations

import io

import pytest
from rclpy.parameter import Parameter

from helpers.corpus import CORPUS


class NoRig:
    """Stands in for the rig client: counts every call, plays nothing."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def __getattr__(self, name):
        def call(*args, **kwargs):
            self.calls.append(name)
            raise AssertionError(f"the rig was asked for ({name}) with a bad target")
        return call


@pytest.fixture(scope="module")
def harness():
    from conftest import RosHarness
    h = RosHarness()
    try:
        yield h
    finally:
        h.close()


@pytest.mark.parametrize("name,content,field", CORPUS, ids=[c[0] for c in CORPUS])
def test_iterate_refuses_the_bad_target_before_the_rig_and_writes_nothing(harness, tmp_path, name, content, field):
    from ilc_drivefile.iterate import EXIT_BAD_INPUT, run_iterate
    from ilc_drivefile.node import IlcNode

    path = tmp_path / name
    path.write_bytes(content)
    out_dir = tmp_path / "runs"
    node = IlcNode(context=harness.context, parameter_overrides=[
        Parameter("target_file", value=str(path)), Parameter("output_dir", value=str(out_dir))])
    node.rig = rig = NoRig()
    try:
        out, err = io.StringIO(), io.StringIO()
        assert run_iterate(node, out, err=err) == EXIT_BAD_INPUT
        assert out.getvalue() == ""
        lines = err.getvalue().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"iterate: error: {path}: "), lines
        assert "Traceback" not in err.getvalue()
        assert rig.calls == []
        assert not out_dir.exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == [name]
    finally:
        node.destroy_node()
