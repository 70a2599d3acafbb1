"""The command lines of iterate, rig_sim and runs: --help plays nothing, an unknown parameter name is
refused with the closest known one, malformed ROS arguments and params files are one line, exit 2."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from conftest import Rig, env as _env, executable, next_domain_id

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)

pytest.importorskip("rclpy")


def _run(pkg: str, exe: str, args: list[str], cwd: Path, domain: int | None = None,
         timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([executable(pkg, exe), *args], env=_env(domain if domain is not None else next_domain_id()),
                          capture_output=True, text=True, timeout=timeout, cwd=cwd)


def _one_line(out: subprocess.CompletedProcess, prog: str, *needles: str) -> str:
    text = out.stdout + out.stderr
    assert out.returncode == 2, text
    assert "Traceback" not in text and "[ERROR]" not in text, text
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), text
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _table_rows(text: str) -> dict[str, list[str]]:
    rows = {}
    for line in text.splitlines():
        parts = line.split()
        if line.startswith("  ") and not line.startswith("   ") and len(parts) >= 3:
            rows[parts[0]] = parts[1:3]
    return rows


def test_iterate_help_with_a_rig_on_the_graph_prints_the_table_and_plays_nothing(tmp_path):
    from ilc_drivefile.parameters import PARAMETERS, help_rows
    domain = next_domain_id()
    rig = Rig(domain, "rig:=linear")
    try:
        rig.wait_ready()
        outs = [_run("ilc_drivefile", "iterate", [flag, *extra], tmp_path, domain)
                for flag, extra in (("--help", []), ("-h", ["--ros-args", "-p", "method:=classical"]))]
    finally:
        log = rig.stop()
    for out in outs:
        assert out.returncode == 0 and out.stderr == "", out.stderr
        rows = _table_rows(out.stdout)
        for row in help_rows():
            assert rows.get(row.name, [None])[0] == row.kind, row.name
        assert set(p.name for p in PARAMETERS) <= set(rows)
        assert "exit status" in out.stdout
    assert outs[0].stdout == outs[1].stdout
    assert not (tmp_path / "runs").exists() and list(tmp_path.iterdir()) == []
    after = log.splitlines()[next(i for i, ln in enumerate(log.splitlines()) if "ready" in ln) + 1:]
    assert not any("drive" in ln for ln in after), log       # the rig heard of no drive after it was ready


def test_rig_sim_help_starts_no_rig_and_runs_help(tmp_path):
    from rig_sim.node_params import PARAMETERS
    out = _run("rig_sim", "rig_sim", ["--help"], tmp_path)
    assert out.returncode == 0 and out.stderr == "" and "ready" not in out.stdout
    rows = _table_rows(out.stdout)
    assert set(p.name for p in PARAMETERS) <= set(rows)
    assert rows["rig"][:2] == ["string", '"suspension"'] and rows["seed"][:2] == ["integer", "0"]
    runs = _run("ilc_drivefile", "runs", ["--help"], tmp_path)
    assert runs.returncode == 0 and "export" in runs.stdout


def test_the_help_table_is_what_the_node_declares(ros):
    """Name, type and meaning of every row come from the descriptors the node declares (rclpy
    reports an empty-list default as a byte array: the declared double[] is checked on a value)."""
    from rcl_interfaces.msg import ParameterType
    from ilc_drivefile.node import IlcNode
    from ilc_drivefile.parameters import help_rows
    from rig_contract.rosargs import type_name
    from rig_sim.node_params import help_rows as rig_rows
    from rig_sim.node import RigSimNode

    for node, rows in ((ros.add(IlcNode(context=ros.context)), help_rows()),
                       (ros.add(RigSimNode(context=ros.context)), rig_rows())):
        declared = {d.name: d for d in node.describe_parameters([r.name for r in rows])}
        for r in rows:
            d = declared[r.name]
            assert r.meaning.startswith(d.description), r.name
            if d.type != ParameterType.PARAMETER_BYTE_ARRAY:
                assert r.kind == type_name(d.type), r.name


@pytest.mark.parametrize("args,needles", [
    (["-p", "max_iteration:=3"], ["parameter max_iteration", "unknown parameter", "did you mean max_iterations?"]),
    (["-p", "noequals"], ["-p noequals", "NAME:=VALUE"]),
    (["--params-file", "/nonexistent/p.yaml"], ["/nonexistent/p.yaml", "No such file"]),
    (["--params-file", "{bad}"], ["bad.yaml", "not valid YAML", "line "]),
    (["--params-file", "{unknown}"], ["parameter tolerance", "did you mean tolerance_pct?"]),
    (["--params-file", "{typo}"], ["no block for node /ilc_drivefile", "'ilc_drivfile'"]),
    (["-p", "channel_map:=Fx_long=Fy_lat,Fx_long=Fx_long"], ["channel_map", "'Fx_long' is mapped twice"]),
    (["--bogus"], ["unknown ROS argument", "--bogus"]),
])
def test_iterate_refuses_bad_command_lines_with_one_line(tmp_path, args, needles):
    files = _params_files(tmp_path)
    args = [a.format(**files) for a in args]
    out = _run("ilc_drivefile", "iterate", ["--ros-args", *args, "-p", "rig_timeout_s:=1.0"], tmp_path)
    _one_line(out, "iterate", *needles)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("args,needles", [
    (["-p", "rigg:=linear"], ["parameter rigg", "did you mean rig?"]),
    (["-p", "noequals"], ["-p noequals"]),
    (["--params-file", "/nonexistent/p.yaml"], ["No such file"]),
    (["--params-file", "{bad}"], ["not valid YAML"]),
    (["--params-file", "{rig_unknown}"], ["parameter noise", "did you mean noise_pct?"]),
    (["--params-file", "{typo}"], ["no block for node /rig_sim"]),
])
def test_rig_sim_refuses_bad_command_lines_with_one_line(tmp_path, args, needles):
    files = _params_files(tmp_path)
    out = _run("rig_sim", "rig_sim", ["--ros-args", *[a.format(**files) for a in args]], tmp_path)
    _one_line(out, "rig_sim", *needles)
    assert "ready" not in out.stdout


def test_a_block_for_another_node_is_a_warning_and_the_own_block_applies(tmp_path):
    files = _params_files(tmp_path)
    out = _run("ilc_drivefile", "iterate", ["--ros-args", "--params-file", files["shared"]], tmp_path, timeout=90)
    assert out.returncode == 3, out.stderr                       # its own block's rig_timeout_s: 1 s, no rig
    lines = out.stderr.splitlines()
    assert lines[0] == f"iterate: warning: --params-file {files['shared']}: block 'camera' is not for node " \
                       "/ilc_drivefile: ignored", lines
    assert "within 1 s" in lines[-1] or "within the timeout" in lines[-1], lines
    assert not any("warning" in ln and "rig_sim" in ln for ln in lines)   # the suite's other node: expected there


def _params_files(tmp_path: Path) -> dict[str, str]:
    texts = {
        "bad": "ilc_drivefile:\n  ros__parameters: [1, 2\n",
        "unknown": "ilc_drivefile:\n  ros__parameters:\n    tolerance: 0.5\n",
        "rig_unknown": "rig_sim:\n  ros__parameters:\n    noise: 0.5\n",
        "typo": "ilc_drivfile:\n  ros__parameters:\n    max_iterations: 3\n",
        "shared": ("ilc_drivefile:\n  ros__parameters:\n    rig_timeout_s: 1.0\n"
                   "rig_sim:\n  ros__parameters:\n    rig: linear\n"
                   "camera:\n  ros__parameters:\n    exposure: 3\n"),
    }
    out = {}
    for name, text in texts.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        out[name] = str(path)
    return out
