"""The rig controller's playout logic without ROS (rig_sim.playout): addressing, validation,
the retry cache, interlock trips and reset, abort with a ramp to zero, faults, pacing."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from rig_sim.core.base import cosine_ramp
from rig_sim.core.published import benign_linear_rig
from rig_sim.core.suspension import SuspensionParams, SuspensionRig
from rig_sim.playout import (ABORTED, COMPLETED, FAULT, IDLE, PLAYING, REJECTED, TRIPPED, DriveRequest,
                             PlayoutController, PlayoutWorker)

FS = 256.0


class ListLog:
    """A logger that keeps its lines."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, msg: str) -> None:
        self.lines.append(("info", msg))

    def warning(self, msg: str) -> None:
        self.lines.append(("warning", msg))

    def error(self, msg: str) -> None:
        self.lines.append(("error", msg))


class CountingRig:
    """Wraps a model and counts its playouts."""

    def __init__(self, model) -> None:
        self._model = model
        self.playouts = 0

    def __getattr__(self, name):
        return getattr(self._model, name)

    def start_playout(self, drive, **kw):
        self.playouts += 1
        return self._model.start_playout(drive, **kw)


def sine_drive(seconds: float = 2.0, amp=(300.0, 200.0, 3.0)) -> np.ndarray:
    t = np.arange(int(seconds * FS)) / FS
    w = np.sin(np.pi * t / t[-1]) ** 2
    return np.column_stack([a * np.sin(2 * np.pi * f * t) * w for a, f in zip(amp, (2.0, 3.0, 1.5))])


def request(model, data: np.ndarray, drive_id: str = "d1", rig_name: str = "", **kw) -> DriveRequest:
    return DriveRequest.from_array(drive_id, data, rig_name=rig_name or model.name,
                                   sample_rate=kw.pop("sample_rate", model.sample_rate),
                                   channels=kw.pop("channels", model.drive_channels),
                                   units=kw.pop("units", model.drive_units), **kw)


def controller(model, **kw) -> PlayoutController:
    kw.setdefault("logger", ListLog())
    return PlayoutController(model, kw.pop("rig_name", model.name), **kw)


# -- addressing -------------------------------------------------------------------------------
def test_drives_addressed_to_another_rig_are_ignored_with_one_warning_per_id():
    model = CountingRig(benign_linear_rig())
    ctl = controller(model, rig_name="rig_a")
    d = sine_drive(0.5)
    for name in ("rig_b", "", "rig_b"):
        assert ctl.handle(request(model, d, "x", rig_name=name)) is None
    assert ctl.handle(request(model, d, "y", rig_name="RIG_A")) is None     # names are exact
    assert model.playouts == 0 and ctl.snapshot().state == IDLE
    warnings = [m for level, m in ctl.log.lines if level == "warning"]
    assert len(warnings) == 2 and "'x'" in warnings[0] and "rig 'rig_b'" in warnings[0]
    assert "'y'" in warnings[1]
    assert ctl.handle(request(model, d, "z", rig_name="rig_a")).result == COMPLETED
    assert model.playouts == 1


def test_an_empty_rig_name_is_not_addressed_to_any_rig():
    model = benign_linear_rig()
    ctl = controller(model)
    req = DriveRequest.from_array("e", sine_drive(0.5), rig_name="", sample_rate=FS, channels=model.drive_channels)
    assert ctl.handle(req) is None
    assert "no rig (rig_name is empty)" in ctl.log.lines[-1][1]


# -- validation -------------------------------------------------------------------------------
@pytest.mark.parametrize("change,words", [
    ({"channels": ["drive_Fx", "drive_Fy", "Z"]}, ["missing drive_Z", "unknown Z"]),
    ({"channels": ["drive_Fx", "drive_Fx", "drive_Z"]}, ["repeat", "drive_Fx"]),
    ({"units": ["N", "N", "m"]}, ["drive_Z", "in m", "takes mm"]),
    ({"sample_rate": 200.0}, ["sample_rate 200 Hz", "256 Hz"]),
])
def test_invalid_drives_are_rejected_with_the_reason(change, words):
    model = CountingRig(benign_linear_rig())
    ctl = controller(model)
    out = ctl.handle(request(model, sine_drive(0.5), **change))
    assert out.result == REJECTED and out.samples_played == 0 and out.response.shape == (0, 3)
    for w in words:
        assert w in out.reason, out.reason
    assert model.playouts == 0 and ctl.snapshot().state == IDLE      # a rejection is no trip


def test_unequal_empty_and_non_finite_drives_are_rejected():
    model = benign_linear_rig()
    ctl = controller(model)
    d = sine_drive(0.5)
    uneven = DriveRequest("u", model.name, FS, model.drive_channels, model.drive_units,
                          [d[:, 0], d[:, 1], d[:-1, 2]])
    assert "unequal or zero lengths [127, 128]" in ctl.handle(uneven).reason
    empty = request(model, np.zeros((0, 3)), "e")
    assert "unequal or zero lengths [0]" in ctl.handle(empty).reason
    bad = d.copy()
    bad[17, 1] = np.nan
    out = ctl.handle(request(model, bad, "n"))
    assert out.result == REJECTED and "NaN or Inf (drive_Fy, sample 17)" in out.reason


def test_channels_are_matched_by_name_in_any_order():
    d = sine_drive(1.0)
    ref = benign_linear_rig(seed=2).play(d)
    model = benign_linear_rig(seed=2)
    order = [2, 0, 1]
    req = DriveRequest.from_array("o", d[:, order], rig_name=model.name, sample_rate=FS,
                                  channels=[model.drive_channels[i] for i in order])
    out = controller(model).handle(req)
    assert out.result == COMPLETED
    np.testing.assert_array_equal(out.response, ref)


# -- retry cache --------------------------------------------------------------------------------
def test_a_retried_drive_id_is_answered_from_the_cache_not_played_twice():
    model = CountingRig(benign_linear_rig(noise_pct=0.5, seed=1))   # noise: a second playout would differ
    ctl = controller(model, cache_size=2)
    d = sine_drive(1.0)
    first = ctl.handle(request(model, d, "r1"))
    again = ctl.handle(request(model, d, "r1"))
    assert first.result == again.result == COMPLETED
    assert not first.from_cache and again.from_cache
    np.testing.assert_array_equal(again.response, first.response)
    assert model.playouts == 1 and ctl.snapshot().playouts_completed == 1
    ctl.handle(request(model, d, "r2"))
    ctl.handle(request(model, d, "r3"))          # the cache keeps the last two: r1 is played again
    assert ctl.handle(request(model, d, "r1")).from_cache is False and model.playouts == 4


# -- interlocks --------------------------------------------------------------------------------
def test_trip_then_reject_until_reset():
    model = benign_linear_rig(noise_pct=0.0)
    for spec in model.responses:
        spec.limit = 150.0
    states = []
    ctl = controller(model, block_size=64, on_state=lambda st: states.append(st.state))
    out = ctl.handle(request(model, sine_drive(2.0), "t1"))
    assert out.result == TRIPPED and out.channel in model.response_channels
    assert "response limit 150 N exceeded" in out.reason
    assert 0 < out.samples_played < 512 and out.response.shape == (out.samples_played, 3)
    st = ctl.snapshot()
    assert (st.state, st.channel, st.reason, st.drive_id) == (TRIPPED, out.channel, out.reason, "t1")
    rejected = ctl.handle(request(model, sine_drive(0.5, (1.0, 1.0, 0.01)), "t2"))
    assert rejected.result == REJECTED and "rig is tripped" in rejected.reason and "rig/reset" in rejected.reason
    assert ctl.reset() == (True, "trip cleared")
    assert ctl.snapshot().state == IDLE and ctl.snapshot().reason == ""
    assert ctl.handle(request(model, sine_drive(0.5, (1.0, 1.0, 0.01)), "t2")).result == COMPLETED
    assert ctl.reset() == (True, "rig was not tripped")
    assert states == [PLAYING, TRIPPED, IDLE, PLAYING, IDLE, IDLE]


def test_drive_limit_and_stroke_trip_on_the_drive_channel():
    model = benign_linear_rig()
    ctl = controller(model)
    d = sine_drive(0.5)
    d[20, 0] = 1.5 * model.drive_limits[0]
    out = ctl.handle(request(model, d, "lim"))
    assert (out.result, out.channel, out.samples_played) == (TRIPPED, "drive_Fx", 0)
    assert "drive limit" in out.reason
    rig = SuspensionRig(noise_pct=0.0, params=SuspensionParams(stroke=(0.075, 0.075, 0.02)))
    ctl = controller(rig, block_size=32)
    t = np.arange(int(2 * FS)) / FS
    z = np.zeros((t.size, 3))
    z[:, 2] = 30.0 * np.clip(t, 0, 1)
    out = ctl.handle(request(rig, z, "stroke"))
    assert (out.result, out.channel) == (TRIPPED, "Z_cmd") and "stroke" in out.reason
    assert ctl.snapshot().state == TRIPPED


def test_a_model_failure_is_a_fault_until_reset():
    model = benign_linear_rig()

    class Broken:
        def __getattr__(self, name):
            return getattr(model, name)

        def start_playout(self, drive, **kw):
            raise RuntimeError("servo controller offline")

    ctl = controller(Broken())
    out = ctl.handle(request(model, sine_drive(0.5), "f1"))
    assert out.result == REJECTED and "internal error" in out.reason and "offline" in out.reason
    assert ctl.snapshot().state == FAULT
    assert "rig is fault" in ctl.handle(request(model, sine_drive(0.5), "f2")).reason
    assert ctl.reset() == (True, "fault cleared")


# -- abort --------------------------------------------------------------------------------------
def test_abort_mid_playout_ramps_the_drive_to_zero_and_answers_aborted():
    rig = SuspensionRig(noise_pct=0.0)
    blocks = []
    ctl = controller(rig, block_size=64)

    def on_block(ev):
        blocks.append(ev)
        if len(blocks) == 3:
            ok, message = ctl.abort()
            assert ok and "at sample 192 of 1024" in message and "0.25 s" in message

    ctl.on_block = on_block
    d = sine_drive(4.0, (2000.0, 1500.0, 15.0))
    out = ctl.handle(request(rig, d, "a1"))
    assert out.result == ABORTED and out.samples_played == 192
    assert out.response.shape == (192, 3)
    assert "after 192 of 1024 samples" in out.reason and "64 samples (0.25 s)" in out.reason
    # the drive as played: the drive up to sample 192, then a cosine from u[192] to exactly zero
    assert out.drive_played.shape == (192 + 64, 3)
    np.testing.assert_array_equal(out.drive_played[:192], d[:192])
    np.testing.assert_allclose(out.drive_played[192:], d[192] * cosine_ramp(64)[:, None])
    assert np.all(out.drive_played[-1] == 0.0)
    assert np.all(np.diff(np.abs(out.drive_played[192:]), axis=0) <= 1e-12)
    # the ramp was simulated and streamed: the response is continuous and ends unloaded
    streamed = np.concatenate([b.response for b in blocks])
    assert streamed.shape[0] == 256
    np.testing.assert_array_equal(streamed[:192], out.response)
    peak = np.abs(streamed).max(axis=0)
    assert np.all(np.abs(streamed[-1]) < 0.15 * peak), (streamed[-1], peak)
    # the same drive, uninterrupted, gives the same first 192 samples (a fresh rig, same seed)
    np.testing.assert_allclose(SuspensionRig(noise_pct=0.0).play(d)[:192], out.response, rtol=1e-12, atol=1e-9)
    st = ctl.snapshot()
    assert st.state == IDLE and st.playouts_completed == 0
    assert ctl.abort() == (False, "nothing to abort: the rig is idle")


def test_abort_before_the_first_sample_plays_nothing():
    model = benign_linear_rig()
    ctl = controller(model)
    ctl.on_state = lambda st: ctl.abort() if st.state == PLAYING else None
    out = ctl.handle(request(model, sine_drive(1.0), "a0"))
    assert out.result == ABORTED and out.samples_played == 0 and out.response.shape == (0, 3)
    assert "before the first sample" in out.reason


def test_a_second_abort_while_ramping_is_refused():
    model = benign_linear_rig()
    answers = []
    ctl = controller(model, block_size=16)

    def on_block(ev):
        if ev.first_sample in (32, 64):
            answers.append(ctl.abort())

    ctl.on_block = on_block
    assert ctl.handle(request(model, sine_drive(1.0), "a2")).result == ABORTED
    assert answers[0][0] is True and answers[1] == (False, "drive 'a2' is already being aborted")


# -- real time and the worker -----------------------------------------------------------------------
def test_blocks_are_released_in_real_time():
    model = benign_linear_rig()
    times = []
    ctl = controller(model, block_size=32, real_time_factor=8.0,
                     on_block=lambda ev: times.append((time.monotonic(), ev.first_sample + ev.response.shape[0])))
    t0 = time.monotonic()
    out = ctl.handle(request(model, sine_drive(1.0), "rt"))
    assert out.result == COMPLETED and len(times) == 8
    for t, stop in times:                      # no block before its last sample is due
        assert t - t0 >= stop / FS / 8.0 - 1e-3


def test_worker_plays_in_order_and_close_aborts_the_playout_in_flight():
    model = benign_linear_rig()
    outcomes, playing = [], threading.Event()
    ctl = controller(model, block_size=32, real_time_factor=1.0,
                     on_state=lambda st: playing.set() if st.state == PLAYING and st.drive_id == "w2" else None)
    worker = PlayoutWorker(ctl, outcomes.append)
    try:
        worker.submit(request(model, sine_drive(0.25), "w1"))
        worker.submit(request(model, sine_drive(8.0), "w2"))   # 8 s in real time
        assert playing.wait(10.0)
    finally:
        worker.close()
    assert [o.drive_id for o in outcomes] == ["w1", "w2"]
    assert outcomes[0].result == COMPLETED
    assert outcomes[1].result == ABORTED and "shutting down" in outcomes[1].reason
    assert outcomes[1].samples_played < 8 * 256
