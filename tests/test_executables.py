"""The `ros2 run` contract, and iterate against rig_sim in separate processes (real DDS)."""
from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest

from conftest import Rig, env as _env, executable, next_domain_id

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)

EXECUTABLES = [("ilc_drivefile", "iterate"), ("rig_sim", "rig_sim")]


@pytest.mark.parametrize("pkg,exe", EXECUTABLES)
def test_ros2_run_contract(pkg, exe):
    path = executable(pkg, exe)
    assert os.path.isfile(path), path
    assert os.access(path, os.X_OK), f"{path} is not executable"
    from ament_index_python.packages import get_resource
    content, _ = get_resource("packages", pkg)
    assert content is not None


def _run_iterate(args: list[str], domain: int, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run([executable("ilc_drivefile", "iterate"), "--ros-args", *args], env=_env(domain),
                          capture_output=True, text=True, timeout=timeout)


def test_iterate_against_rig_sim_in_another_process(tmp_path: Path):
    domain = next_domain_id()
    rig = Rig(domain, "rig:=linear", "seed:=2")
    try:
        out = _run_iterate(["-p", f"output_dir:={tmp_path}", "-p", "identification_s:=32.0",
                            "-p", "gain:=1.0", "-p", "max_iterations:=4"], domain, timeout=180)
    finally:
        rig_log = rig.stop()
    assert out.returncode == 0, out.stdout + out.stderr + rig_log
    assert "Traceback" not in out.stdout + out.stderr
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("k=")]
    assert len(lines) >= 2 and "Fx_long" in lines[0] and "Fz_vert" in lines[0]
    summary = json.loads((tmp_path / "latest" / "summary.json").read_text())
    assert summary["converged"] is True
    assert summary["rig"] == "linear"
    assert summary["channel_names"] == ["Fx_long", "Fy_lat", "Fz_vert"]
    assert summary["playouts"]["identification"] == 1 and summary["playouts"]["initial"] == 1
    assert summary["playouts"]["total"] == 1 + summary["playouts"]["iteration"]
    ks = [it["k"] for it in summary["iterations"]]
    assert ks == list(range(len(ks)))
    assert max(summary["iterations"][-1]["rms_error_pct"]) < summary["tolerance_pct"]
    assert (tmp_path / "latest" / "drive_final.drv").is_file()
    assert (tmp_path / "latest" / "drive_final.csv").is_file()


def test_iterate_into_a_pipe_closed_after_one_line_converges_and_exits_0(tmp_path: Path):
    """``iterate | head -1``: the console goes silent after the first line, the campaign converges,
    exit 0, every file written (was exit 4, "failure: output: Broken pipe")."""
    domain = next_domain_id()
    rig = Rig(domain, "rig:=linear", "seed:=2")
    try:
        proc = subprocess.Popen([executable("ilc_drivefile", "iterate"), "--ros-args", "-p", f"output_dir:={tmp_path}",
                                 "-p", "identification_s:=32.0", "-p", "gain:=1.0"], env=_env(domain),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert proc.stdout is not None and proc.stderr is not None
        first = proc.stdout.readline()
        proc.stdout.close()                           # what head -1 does
        rc = proc.wait(timeout=180)
        err = proc.stderr.read()
    finally:
        rig_log = rig.stop()
    assert first.startswith("identification:"), first
    assert rc == 0, err + rig_log
    assert "Traceback" not in err and "Broken pipe" not in err
    summary = json.loads((tmp_path / "latest" / "summary.json").read_text())
    assert summary["converged"] is True and summary["failure"] is None
    for name in ("drive_final.drv", "drive_final.csv", "campaign.mcap", "report.md"):
        assert (tmp_path / "latest" / name).is_file(), name


def test_the_ros_log_file_holds_the_run_and_the_console_shows_each_line_once(tmp_path: Path):
    """Iteration lines and errors also go through the rclpy logger: the ROS log file (ROS_LOG_DIR)
    of a converged run holds every iteration line and the final line, a failed run's its error line;
    on the console each line appears once (stdout: iterations; stderr: the logger's own lines)."""
    domain = next_domain_id()
    logs = tmp_path / "log"
    rig = Rig(domain, "rig:=linear", "seed:=2")
    try:
        run_env = {**_env(domain), "ROS_LOG_DIR": str(logs / "ok")}
        ok = subprocess.run([executable("ilc_drivefile", "iterate"), "--ros-args", "-p", f"output_dir:={tmp_path}",
                             "-p", "identification_s:=32.0"], env=run_env, capture_output=True, text=True, timeout=180)
    finally:
        rig.stop()
    failed = subprocess.run([executable("ilc_drivefile", "iterate"), "--ros-args", "-p", "rig_timeout_s:=1.0",
                             "-p", f"output_dir:={tmp_path / 'none'}"],
                            env={**_env(next_domain_id()), "ROS_LOG_DIR": str(logs / "failed")},
                            capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and failed.returncode == 3, ok.stderr + failed.stderr
    text = "".join(p.read_text() for p in (logs / "ok").glob("*.log"))
    iterations = [ln for ln in ok.stdout.splitlines() if ln.startswith("k=")]
    assert len(iterations) >= 2
    for line in iterations + [ok.stdout.splitlines()[-1]]:
        assert f"[ilc_drivefile]: {line}" in text, line
    assert "[INFO]" in text and "rig 'linear' at 256 Hz" in text
    assert not any("k=" in ln for ln in ok.stderr.splitlines())                  # not twice on the console
    assert sum("rig 'linear' at 256 Hz" in ln for ln in ok.stderr.splitlines()) == 1
    (err_line,) = [ln for ln in failed.stderr.splitlines() if "error:" in ln]
    failed_log = "".join(p.read_text() for p in (logs / "failed").glob("*.log"))
    assert f"[ERROR]" in failed_log and err_line in failed_log, failed_log


def _one_line_error(out: subprocess.CompletedProcess) -> str:
    text = out.stdout + out.stderr
    assert "Traceback" not in text, text
    errors = [ln for ln in out.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1, text
    assert "error:" not in out.stdout, out.stdout
    return errors[0]


def test_unreadable_target_file_gives_one_line_error(tmp_path: Path):
    missing = tmp_path / "no_such_target.rsp"
    out = _run_iterate(["-p", f"target_file:={missing}", "-p", f"output_dir:={tmp_path / 'runs'}"],
                       next_domain_id(), timeout=60)
    assert out.returncode == 2
    assert "no_such_target.rsp" in _one_line_error(out)
    assert not (tmp_path / "runs").exists()


def test_missing_rig_gives_one_line_error_and_no_hang(tmp_path: Path):
    t0 = time.monotonic()
    out = _run_iterate(["-p", "rig_timeout_s:=2.0", "-p", f"output_dir:={tmp_path / 'runs'}"],
                       next_domain_id(), timeout=60)
    assert time.monotonic() - t0 < 30
    assert out.returncode == 3
    assert "no rig" in _one_line_error(out)
    assert not (tmp_path / "runs").exists()


def test_bad_parameter_gives_one_line_error(tmp_path: Path):
    out = _run_iterate(["-p", "method:=newton", "-p", f"output_dir:={tmp_path}"], next_domain_id(), timeout=60)
    assert out.returncode == 2
    assert "method" in _one_line_error(out)


def test_target_with_wrong_sample_rate_or_channels_is_refused(tmp_path: Path):
    """The target is checked against the rig's channels and (not resampled) sample rate before any playout."""
    import numpy as np
    from ilc_drivefile.core.files import write_time_history
    from ilc_drivefile.core.records import TimeHistory

    domain = next_domain_id()
    rig = Rig(domain, "rig:=linear")
    try:
        data = np.zeros((1024, 3))
        slow = tmp_path / "slow.csv"
        write_time_history(slow, TimeHistory(data, 200.0, ("Fx_long", "Fy_lat", "Fz_vert"), ("N",) * 3))
        out = _run_iterate(["-p", f"target_file:={slow}", "-p", f"output_dir:={tmp_path / 'runs'}",
                            "-p", "target_resample:=false"], domain, 60)      # (by default it is resampled)
        assert out.returncode == 2
        line = _one_line_error(out)
        assert "slow.csv" in line and "sample_rate" in line and "target_resample:=true" in line
        two = tmp_path / "two.csv"
        write_time_history(two, TimeHistory(data[:, :2], 256.0, ("Fx_long", "Fy_lat"), ("N",) * 2))
        out = _run_iterate(["-p", f"target_file:={two}", "-p", f"output_dir:={tmp_path / 'runs'}"], domain, 60)
        assert out.returncode == 2
        line = _one_line_error(out)
        assert "two.csv" in line and "channels" in line
        assert not (tmp_path / "runs").exists()
    finally:
        rig.stop()


@pytest.mark.parametrize("param,word", [("rig:=nonsense", "rig"), ("real_time_factor:=-1.0", "real_time_factor"),
                                        ("response_limits:=[1.0]", "response_limits")])
def test_rig_sim_bad_parameter_gives_one_line_error(param, word):
    out = subprocess.run([executable("rig_sim", "rig_sim"), "--ros-args", "-p", param],
                         env=_env(next_domain_id()), capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    text = out.stdout + out.stderr
    assert "Traceback" not in text
    errors = [ln for ln in text.splitlines() if "error:" in ln]
    assert len(errors) == 1 and f"parameter {word}" in errors[0], text
