"""A rig never plays a stale drive, and a restarted rig gets its drive again.

The ILC aborts what it gives up on (a dead rig, a timeout, a stop: lease revoked, rig/abort
called); the rig refuses to start or to finish a drive whose deadline passed, whose requester
went silent, or during which the rig itself froze; a rig that restarted (a new instance id) or
reports idle while a drive is in flight gets it resent at once, and the retry cache keeps it from
playing twice. Process tests through the executables, plus the rules ROS-free and in one process.
"""
from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import env as _env, executable, next_domain_id, road_like_target, stop_process

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)


class Timed:
    """A process whose output lines are kept with their arrival times."""

    def __init__(self, cmd: list[str], domain: int) -> None:
        self.proc = subprocess.Popen(cmd, env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line))

    def text(self) -> str:
        return "".join(ln for _, ln in self.lines)

    def when(self, needle: str, timeout: float = 60.0, after: float = 0.0) -> float:
        """The arrival time of the first line containing ``needle`` (after ``after``)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for t, ln in list(self.lines):
                if t >= after and needle in ln:
                    return t
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.02)
        raise AssertionError(f"no line with {needle!r}:\n{self.text()}")

    def stop(self, sig=signal.SIGINT) -> str:
        stop_process(self.proc, self._reader, sig)
        return self.text()


#: the rig's namespace: iterate is told where it is (no discovery grace for a second rig)
NS = "/bench"


def rig_sim(domain: int, *params: str) -> Timed:
    return Timed([executable("rig_sim", "rig_sim"), "--ros-args", *[a for p in params for a in ("-p", p)],
                  "-r", f"__ns:={NS}"], domain)


def iterate(domain: int, *params: str) -> Timed:
    return Timed([executable("ilc_drivefile", "iterate"), "--ros-args",
                  *[a for p in (f"rig_namespace:={NS}", *params) for a in ("-p", p)]], domain)


def _drive_id(line: str) -> str:
    return line.split("playing drive '", 1)[1].split("'", 1)[0]


class Results:
    """rig/playout_result as a listener in the test process sees it."""

    def __init__(self, ros) -> None:
        from rclpy.node import Node
        from rig_contract.qos import RESULT_TOPIC, RESULTS
        from rig_msgs.msg import PlayoutResult
        self.got: list = []
        self.node = ros.add(Node("result_listener", context=ros.context))
        self.node.create_subscription(PlayoutResult, f"{NS}/{RESULT_TOPIC}", self.got.append, RESULTS)

    def wait(self, drive_id: str, timeout: float):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for r in list(self.got):
                if r.drive_id == drive_id:
                    return r
            time.sleep(0.05)
        return None


def test_a_rig_frozen_mid_playout_ramps_the_abandoned_drive_down_when_it_resumes(ros, tmp_path):
    from rig_contract.codes import RESULT_CODES
    domain = ros.domain_id
    results = Results(ros)
    rig = rig_sim(domain, "rig:=linear", "real_time_factor:=1.0")
    ilc = None
    try:
        rig.when("ready")
        ilc = iterate(domain, "identification_s:=32.0", f"output_dir:={tmp_path}", "rig_timeout_s:=20.0")
        t_play = rig.when("playing drive")
        drive_id = _drive_id(next(ln for _, ln in rig.lines if "playing drive" in ln))
        time.sleep(max(0.0, t_play + 2.0 - time.monotonic()))     # 2 s into the 32 s identification
        rig.proc.send_signal(signal.SIGSTOP)
        stopped = time.monotonic()
        code = ilc.proc.wait(timeout=30)
        gave_up = time.monotonic() - stopped
        ilc.stop()
        assert code == 3, ilc.text()
        assert "silent" in ilc.text() and f"gave drive {drive_id} up" in ilc.text(), ilc.text()
        time.sleep(max(0.0, stopped + 6.0 - time.monotonic()))    # iterate has exited; frozen 6 s in all
        rig.proc.send_signal(signal.SIGCONT)
        resumed = time.monotonic()
        answer = results.wait(drive_id, timeout=15.0)
        assert answer is not None, rig.text()
        answered_after = time.monotonic() - resumed
    finally:
        if ilc is not None:
            ilc.stop()
        rig.proc.send_signal(signal.SIGCONT)
        log = rig.stop()
    print(f"iterate gave up {gave_up:.1f} s after SIGSTOP; answered {answered_after:.2f} s after SIGCONT: "
          f"{answer.reason}")
    assert gave_up < 10.0, gave_up
    assert answer.result == RESULT_CODES["aborted"], (answer.result, answer.reason, log)
    assert answer.samples_played < 32 * 256 and "aborted" in answer.reason
    assert answered_after < 5.0, answered_after                   # it ramped down at once, did not play on
    aborted = [ln for ln in log.splitlines() if drive_id in ln and "aborted" in ln]
    assert aborted, log
    assert "Traceback" not in log


def test_a_rig_restarted_mid_playout_gets_the_drive_again_and_the_campaign_converges(tmp_path):
    from ilc_drivefile.core.files import write_time_history
    from ilc_drivefile.core.records import TimeHistory
    domain = next_domain_id()
    target = tmp_path / "target.csv"
    write_time_history(target, TimeHistory(road_like_target(4.0), 256.0, ("Fx_long", "Fy_lat", "Fz_vert"),
                                           ("N", "N", "N")))
    params = ("rig:=linear", "real_time_factor:=2.0", "status_period_s:=3.0")
    first = rig_sim(domain, *params)
    second = ilc = None
    try:
        first.when("ready")
        ilc = iterate(domain, "identification_s:=16.0", "nfft:=256", f"target_file:={target}",
                      f"output_dir:={tmp_path / 'runs'}", "rig_timeout_s:=20.0")
        t_play = first.when("playing drive")
        drive_id = _drive_id(next(ln for _, ln in first.lines if "playing drive" in ln))
        time.sleep(max(0.0, t_play + 2.0 - time.monotonic()))      # 2 s into the 8 s identification
        first.proc.kill()
        killed = time.monotonic()
        second = rig_sim(domain, *params)
        ready = second.when("ready")
        assert ready - killed < 3.0 + 2.0, ready - killed           # (up within 3 s, plus this machine's load)
        replayed = second.when(f"playing drive '{drive_id}'", timeout=20.0)
        resent = ilc.when("the rig restarted", timeout=20.0)
        code = ilc.proc.wait(timeout=180)
    finally:
        if ilc is not None:
            ilc.stop()
        first.stop()
        log = second.stop() if second is not None else ""
    out = ilc.text()
    print(f"new rig ready {ready - killed:.1f} s after the kill; drive resent {resent - ready:.2f} s and played "
          f"{replayed - ready:.2f} s after its first status")
    assert replayed - ready < 5.0, (replayed - ready, out)       # resent within 5 s of the new rig's first status
    assert resent - ready < 5.0 and f"drive {drive_id}" in out
    assert code == 0, out + log
    summary = json.loads((tmp_path / "runs" / "latest" / "summary.json").read_text())
    assert summary["converged"] and summary["playouts"]["identification"] == 1
    assert log.count(f"playing drive '{drive_id}'") == 1, log     # played once by the new rig
    assert "Traceback" not in out + log


# -- the rules, in one process -------------------------------------------------------------------
def _controller(**kw):
    from rig_sim.core.registry import make_rig
    from rig_sim.playout import PlayoutController
    return PlayoutController(make_rig("linear"), "bench", block_size=64, **kw)


def _request(ctrl, seconds: float, **kw):
    from dataclasses import replace
    from rig_sim.playout import DriveRequest
    n = int(seconds * ctrl.model.sample_rate)
    data = np.zeros((n, len(ctrl.model.drive_channels)))
    data[:, 0] = 50.0 * np.sin(np.linspace(0, 20, n))
    req = DriveRequest.from_array("d-1", data, rig_name="bench", sample_rate=ctrl.model.sample_rate,
                                  channels=ctrl.model.drive_channels)
    return replace(req, **kw)


def test_a_lease_not_renewed_ramps_the_drive_down_and_a_renewed_one_completes():
    ctrl = _controller(real_time_factor=4.0)
    out = ctrl.handle(_request(ctrl, 8.0, lease_s=0.5, received=time.monotonic()))   # 2 s of playing, no lease
    assert out.result == "aborted" and "silent" in out.reason and 0 < out.samples_played < 8 * 256
    ctrl2 = _controller(real_time_factor=4.0)
    t0 = time.monotonic()
    stop = threading.Event()

    def renew():
        while not stop.wait(0.1):
            ctrl2.renew("d-1", time.monotonic() - t0)

    th = threading.Thread(target=renew, daemon=True)
    th.start()
    try:
        out = ctrl2.handle(_request(ctrl2, 4.0, lease_s=0.5, received=t0))
    finally:
        stop.set()
        th.join()
    assert out.result == "completed", out.reason


def test_a_revoked_lease_or_a_passed_deadline_stops_the_drive():
    ctrl = _controller(real_time_factor=4.0)
    threading.Timer(0.3, ctrl.renew, args=("d-1", -1.0)).start()
    out = ctrl.handle(_request(ctrl, 8.0, lease_s=30.0, received=time.monotonic()))
    assert out.result == "aborted" and "gave it up" in out.reason
    ctrl = _controller(real_time_factor=4.0)
    out = ctrl.handle(_request(ctrl, 8.0, deadline_s=0.5, received=time.monotonic()))
    assert out.result == "aborted" and "deadline" in out.reason
    ctrl = _controller()
    out = ctrl.handle(_request(ctrl, 2.0, deadline_s=10.0, received=time.monotonic() - 11.0))
    assert out.result == "rejected" and "not played" in out.reason and out.samples_played == 0
    out = ctrl.handle(_request(ctrl, 2.0, deadline_s=10.0, lease_s=5.0, received=time.monotonic()))
    assert out.result == "completed"                           # a fresh one plays (as fast as possible)


def test_the_stall_watch_sees_a_gap_in_its_own_ticks():
    from rig_sim.staleness import StallWatch
    watch = StallWatch(0.5, tick_s=0.02)
    try:
        t0 = time.monotonic() - 5.0                            # a drive received 5 s ago
        time.sleep(0.1)
        assert watch.stalled(t0) == 0.0 and abs(watch.receipt_time() - time.monotonic()) < 0.05
        with watch._lock:                                      # the process "froze" 2 s ago
            watch._last = time.monotonic() - 2.0
        assert watch.stalled(t0) > 1.9                         # noticed even before the ticks resume
        time.sleep(0.1)
        assert watch.stalled(t0) > 1.9 and watch.stalled(time.monotonic()) == 0.0
        assert time.monotonic() - watch.receipt_time() > 1.9   # a drive arriving now may have come during it
    finally:
        watch.close()


def test_in_flight_resends_on_a_new_instance_and_after_two_idle_periods():
    from ilc_drivefile.rig_watch import InFlight, StatusSeen
    f = InFlight("d", "aaaa", period=1.0, now=0.0)
    f.status(StatusSeen(idle=True, drive_id="", instance="aaaa", at=-0.5))      # from before the send
    assert f.due(0.1) == ""
    f.status(StatusSeen(idle=False, drive_id="d", instance="aaaa", at=0.1))
    assert f.due(5.0) == ""                                                     # playing it
    f.status(StatusSeen(idle=True, drive_id="", instance="bbbb", at=6.0))       # restarted
    assert "restarted" in f.due(6.0)
    f.resent("bbbb", f.due(6.0), now=6.1)
    f.status(StatusSeen(idle=True, drive_id="", instance="bbbb", at=6.5))
    assert f.due(6.6) == ""                                                     # too soon to tell
    f.status(StatusSeen(idle=True, drive_id="", instance="bbbb", at=7.2))
    assert "still idle" in f.due(7.2)                                           # the resend was lost
    g = InFlight("d", "", period=1.0, now=0.0)                                  # a bridge without instance ids
    g.status(StatusSeen(idle=True, drive_id="", instance="", at=0.5))
    assert g.due(2.4) == "" and "idle" in g.due(2.6)


@pytest.mark.parametrize("scenario", ["timeout"])
def test_a_drive_given_up_on_after_its_timeout_is_aborted_on_the_rig(ros, scenario):
    """In one process over DDS: the rig plays 4x slower than real time, the client gives up after
    its two attempts and the rig answers the drive ABORTED (lease revoked, rig/abort)."""
    from rclpy.parameter import Parameter
    from ilc_drivefile.node import IlcNode
    from ilc_drivefile.ros_rig import RigError
    from rig_sim.node import RigSimNode
    results = Results(ros)
    ros.add(RigSimNode(context=ros.context, namespace=NS, parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("real_time_factor", value=0.25)]))
    ilc = ros.add(IlcNode(context=ros.context, parameter_overrides=[Parameter("report_every_iteration", value=False), Parameter("response_timeout_s", value=0.5),
                                                                     Parameter("rig_namespace", value=NS)]))
    ilc.rig.wait_for_rig(10.0)
    drive = np.zeros((512, 3))                                 # 2 s: 8 s at 0.25 x real time
    t0 = time.monotonic()
    with pytest.raises(RigError, match="2 attempts"):
        ilc.rig.play(drive, purpose="iteration", iteration=1)
    assert time.monotonic() - t0 < 7.0
    drive_id = f"{ilc.rig.campaign_tag}-0001-iteration"
    answer = results.wait(drive_id, timeout=5.0)
    assert answer is not None and answer.result == 3 and answer.samples_played < 512, answer
