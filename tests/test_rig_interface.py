"""The rig interface over DDS, as a lab meets it: several rigs on one domain, a rig that dies
mid-playout, limits that must never be crossed, and rig and ILC in two network namespaces."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
import time
import uuid

import pytest

from conftest import Rig, env as _env, executable, next_domain_id
from helpers.processes import error_lines, iterate

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)


def test_two_rigs_and_no_choice_exit_3_naming_both_and_a_choice_plays_only_that_one(tmp_path):
    domain = next_domain_id()
    rigs = [Rig(domain, "rig:=suspension", ns="/rig_a"), Rig(domain, "rig:=linear", ns="/rig_b")]
    try:
        for r in rigs:
            r.wait_ready()
        out = iterate(domain, tmp_path / "none")
        assert out.returncode == 3, out.stdout + out.stderr
        (line,) = error_lines(out)
        assert "'/rig_a'" in line and "'/rig_b'" in line and "rig_namespace" in line
        assert not (tmp_path / "none").exists()
        out = iterate(domain, tmp_path / "b", "rig_namespace:=/rig_b")
        assert out.returncode == 0, out.stdout + out.stderr
        summary = json.loads((tmp_path / "b" / "latest" / "summary.json").read_text())
        assert summary["rig"] == "rig_b" and summary["converged"]      # a rig in a namespace is named by it
    finally:
        logs = [r.stop() for r in rigs]
    assert "ignoring drive" not in logs[0] and "tripped" not in logs[0]   # rig_a saw no drive at all


def test_a_rig_killed_mid_playout_ends_the_campaign_within_10_s(tmp_path):
    domain = next_domain_id()
    rig = Rig(domain, "rig:=linear", "real_time_factor:=1.0")
    lines: list[str] = []
    try:
        proc = subprocess.Popen([executable("ilc_drivefile", "iterate"), "--ros-args", "-p", "identification_s:=32.0",
                                 "-p", f"output_dir:={tmp_path}", "-p", "rig_timeout_s:=60.0"], env=_env(domain),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
        reader.start()
        deadline = time.monotonic() + 60
        while not any("at 256 Hz" in ln for ln in lines) and time.monotonic() < deadline:
            time.sleep(0.1)                          # iterate found the rig and starts identifying
        assert any("at 256 Hz" in ln for ln in lines), lines
        time.sleep(2.0)                              # inside the 32 s identification playout
        rig.proc.kill()
        killed = time.monotonic()
        proc.wait(timeout=60)
        elapsed = time.monotonic() - killed
        reader.join(timeout=5)
    finally:
        rig.stop()
    err = "".join(lines)
    assert proc.returncode == 3, err
    assert elapsed < 10.0, elapsed
    errors = [ln for ln in lines if ln.startswith("iterate: error:")]
    assert len(errors) == 1 and "silent" in errors[0], err
    assert "Traceback" not in err


def test_tight_drive_limits_are_never_crossed_over_dds(tmp_path):
    domain = next_domain_id()
    # the default target needs about 3.1 kN of Fx_cmd on the default rig: the limit is below that
    rig = Rig(domain, "drive_limits:=[2500.0, 12000.0, 110.0]")
    try:
        out = iterate(domain, tmp_path, "identification_level:=0.05", "max_iterations:=4")
    finally:
        log = rig.stop()
    assert out.returncode in (0, 1), out.stdout + out.stderr + log
    assert "tripped" not in out.stdout + out.stderr
    summary = json.loads((tmp_path / "latest" / "summary.json").read_text())
    assert not summary["failed"]
    assert summary["limited_steps"] and {s["channel"] for s in summary["limited_steps"]} == {"Fx_cmd"}
    assert "Fx_cmd within its limit" in out.stderr


def _netns_available() -> str:
    if os.geteuid() != 0:
        return "needs root to make network namespaces"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip)"
    probe = f"ilcprobe{uuid.uuid4().hex[:6]}"
    if subprocess.run(["ip", "netns", "add", probe], capture_output=True).returncode != 0:
        return "ip netns add is not permitted here"
    subprocess.run(["ip", "netns", "delete", probe], capture_output=True)
    return ""


def _sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True)


def test_rig_and_ilc_in_two_network_namespaces_converge(tmp_path):
    why = _netns_available()
    if why:
        pytest.skip(why)
    tag = uuid.uuid4().hex[:6]
    a, b = f"ilcrig{tag}", f"ilcilc{tag}"
    va, vb = f"vr{tag}", f"vi{tag}"
    domain = next_domain_id()
    try:
        _sh("ip", "netns", "add", a)
        _sh("ip", "netns", "add", b)
        _sh("ip", "link", "add", va, "type", "veth", "peer", "name", vb)
        _sh("ip", "link", "set", va, "netns", a)
        _sh("ip", "link", "set", vb, "netns", b)
        for ns, dev, addr in ((a, va, "10.77.0.1/24"), (b, vb, "10.77.0.2/24")):
            _sh("ip", "-n", ns, "addr", "add", addr, "dev", dev)
            _sh("ip", "-n", ns, "link", "set", dev, "up", "multicast", "on")
            _sh("ip", "-n", ns, "link", "set", "lo", "up")
        rig = Rig(domain, "rig:=linear", netns=a)
        try:
            out = iterate(domain, tmp_path, netns=b)
        finally:
            log = rig.stop()
        assert out.returncode == 0, out.stdout + out.stderr + log
        summary = json.loads((tmp_path / "latest" / "summary.json").read_text())
        assert summary["converged"] and summary["rig"] == "linear"
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "delete", ns], capture_output=True)
