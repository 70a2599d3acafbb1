"""The rig_sim executable as a process: it logs its kernel backend at start, stops cleanly on
SIGINT and SIGTERM, and a bad parameter gives one line on stderr and exit status 2."""
from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

import pytest

from conftest import next_domain_id

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)


def executable() -> str:
    from ament_index_python.packages import get_package_prefix
    return os.path.join(get_package_prefix("rig_sim"), "lib", "rig_sim", "rig_sim")


def env(domain: int | None = None, **extra: str) -> dict[str, str]:
    e = dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id() if domain is None else domain), PYTHONUNBUFFERED="1")
    e.update(extra)
    return e


class Running:
    """rig_sim in a process; stderr collected line by line."""

    def __init__(self, *params: str, domain: int | None = None, **env_extra: str) -> None:
        cmd = [executable()] + (["--ros-args", *[a for p in params for a in ("-p", p)]] if params else [])
        self.proc = subprocess.Popen(cmd, env=env(domain, **env_extra), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.err: list[str] = []
        self._reader = threading.Thread(target=lambda: self.err.extend(iter(self.proc.stderr.readline, "")),
                                        daemon=True)
        self._reader.start()

    def wait_for_line(self, word: str, timeout: float = 30.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.err):
                if word in line:
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no line with {word!r}; stderr: {''.join(self.err)}")

    def stop(self, sig: int) -> tuple[int, str]:
        try:
            self.proc.send_signal(sig)
            rc = self.proc.wait(timeout=15)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(timeout=5)
        out = self.proc.stdout.read()
        return rc, out + "".join(self.err)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_logs_its_kernel_and_stops_cleanly_on_a_signal(sig):
    rig = Running("real_time_factor:=1")                      # an integer for a float is accepted
    try:
        ready = rig.wait_for_line("ready")
    finally:
        rc, text = rig.stop(sig)
    from rig_sim.core.kernel import kernel_backend
    assert "[INFO]" in ready and "[rig_sim]" in ready
    assert f"kernel {kernel_backend()}" in ready and "real_time_factor 1" in ready
    assert rc == 0, text
    assert "Traceback" not in text and "error" not in text.lower()


def test_a_signal_aborts_the_playout_in_flight_and_answers_it(ros):
    from rig_msgs.msg import PlayoutResult, RigStatus
    from helpers.rigclient import RigClient, sine_drive, wait_for
    rig = Running("rig:=linear", "real_time_factor:=1.0", "block_size:=32", domain=ros.domain_id)
    try:
        rig.wait_for_line("ready")
        client = RigClient(ros)
        client.wait_rig()
        client.send(sine_drive(20.0), drive_id="in-flight", rig_name="linear")
        assert wait_for(lambda: client.latest_status().state == RigStatus.STATE_PLAYING)
    finally:
        rc, text = rig.stop(signal.SIGTERM)
    assert rc == 0 and "Traceback" not in text, text
    res = client.result("in-flight", timeout=5.0)
    assert res.result == PlayoutResult.RESULT_ABORTED and "shutting down" in res.reason
    assert 0 < res.samples_played < 20 * 256


def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (Linux: SigCgt in /proc/<pid>/status)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(mask >> (sig - 1) & 1)


def test_a_signal_during_start_up_also_stops_it_cleanly():
    if not os.path.exists(f"/proc/{os.getpid()}/status"):
        pytest.skip("needs /proc")
    rig = Running()
    deadline = time.monotonic() + 20
    while not _catches(rig.proc.pid, signal.SIGTERM) and time.monotonic() < deadline:
        time.sleep(0.005)
    rc, text = rig.stop(signal.SIGTERM)        # while it still imports rclpy, numpy, scipy
    assert rc == 0, text
    assert "Traceback" not in text


def test_without_the_c_kernel_the_twin_runs_and_says_so():
    rig = Running("noise_pct:=0", RIG_SIM_PURE_PYTHON="1")
    try:
        ready = rig.wait_for_line("ready")
    finally:
        rc, text = rig.stop(signal.SIGINT)
    assert "kernel python (RIG_SIM_PURE_PYTHON is set)" in ready
    assert rc == 0 and "Traceback" not in text


@pytest.mark.parametrize("param,name,words", [
    ("seed:=1.5", "seed", "must be an integer, got 1.5"),
    ("noise_pct:=loud", "noise_pct", "must be a number"),
    ("rig:=nonsense", "rig", "unknown rig 'nonsense'"),
    ("real_time_factor:=-1.0", "real_time_factor", "must be >= 0"),
    ("response_limits:=[1.0]", "response_limits", "needs 3 positive values"),
    ("block_size:=0", "block_size", "must be >= 1"),
])
def test_a_bad_parameter_gives_one_line_on_stderr_and_exit_2(param, name, words):
    out = subprocess.run([executable(), "--ros-args", "-p", param], env=env(), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2
    lines = out.stderr.splitlines()
    assert lines == [lines[0]] and lines[0].startswith(f"rig_sim: error: parameter {name}: "), out.stderr
    assert words in lines[0]
    assert out.stdout == "" and "Traceback" not in out.stderr
