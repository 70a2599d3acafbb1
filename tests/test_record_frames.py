"""The record's pure parts: the min/max frames and the campaign timeline."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ilc_drivefile.record.frames import bucket_size, envelope
from ilc_drivefile.record.timeline import Timeline


def test_bucket_size_keeps_the_frame_rate_at_or_below_the_limit():
    def frame_rate(fs, b):
        return fs if b == 1 else 2 * fs / b

    for fs in (100.0, 256.0, 512.0, 2048.0):
        for rate in (20.0, 50.0, 100.0):
            b = bucket_size(fs, rate)
            assert frame_rate(fs, b) <= rate and (b == 1 or frame_rate(fs, b - 1) > rate)
    assert bucket_size(256.0, 300.0) == 1 and bucket_size(512.0, 50.0) == 21


def test_envelope_holds_each_buckets_extremes_in_time_order():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((103, 4))
    pos, v = envelope(x, 10)
    assert v.shape == (2 * 11, 4) and pos.shape == (22,)
    for j in range(11):
        seg = x[10 * j:10 * j + 10]
        for c in range(4):
            lo, hi = seg[:, c].min(), seg[:, c].max()
            order = (lo, hi) if seg[:, c].argmin() <= seg[:, c].argmax() else (hi, lo)
            assert (v[2 * j, c], v[2 * j + 1, c]) == order
    np.testing.assert_array_equal(pos[0::2], np.arange(11) * 10)
    np.testing.assert_array_equal(pos[1::2], np.arange(11) * 10 + np.array([5] * 10 + [1]))   # last bucket: 3 samples
    assert v.max() == x.max() and v.min() == x.min()                                  # peaks are kept


def test_envelope_of_bucket_one_is_the_samples():
    x = np.arange(12.0).reshape(6, 2)
    pos, v = envelope(x, 1)
    np.testing.assert_array_equal(v, x)
    np.testing.assert_array_equal(pos, np.arange(6))


def test_timeline_windows():
    tl = Timeline(1_700_000_000 * 10**9, 256.0, target_samples=1024, gap_s=2.0)
    assert tl.window_start_s(0) is None
    assert tl.place("identification", -1, 16 * 256) == (0.0, False)
    t0, fixed = tl.place("initial", 0, 1024 + 512)
    assert fixed and t0 == 18.0 and tl.window_s == math.ceil(1536 / 256 + 2.0)
    assert tl.place("estimating", 1, 1536) == (18.0 + 8.0, False)
    assert tl.place("iteration", 1, 1536) == (26.0, False)
    assert tl.window_start_s(3) == 18.0 + 3 * 8.0 and tl.lead_samples(1536) == 256
    assert tl.ns(1.5) == tl.t_start_ns + 1_500_000_000
    np.testing.assert_array_equal(tl.sample_ns(1.0, np.array([0, 128])), tl.t_start_ns + np.array([1, 1.5]) * 10**9)
    d = tl.describe()
    assert d["iteration_origin_s"] == 18.0 and d["lead_samples"] == 256 and d["record_samples"] == 1536


def test_timeline_without_identification_starts_at_zero():
    tl = Timeline(0, 100.0, 100)
    assert tl.place("initial", 0, 300)[0] == 0.0
    assert tl.place("iteration", 2, 300)[0] == pytest.approx(2 * math.ceil(3.0 + 2.0))


class _Captured:
    """A stand-in for the writer thread's worker: keeps what write_playout hands it."""

    def __init__(self) -> None:
        self.rows: dict[str, list[np.ndarray]] = {}
        self.stamps: list[np.ndarray] = []
        self.big: list[str] = []

    def add_rows(self, signals, log_ns):
        for topic, data in signals:
            self.rows.setdefault(topic, []).append(np.asarray(data))
        self.stamps.append(np.asarray(log_ns))

    def add_big(self, topic, log_ns, size, buffers):
        assert sum(len(memoryview(b).cast("B")) for b in buffers) == size
        self.big.append(topic)

    def add_small(self, topic, log_ns, data):
        pass

    def checkpoint(self):
        pass


@pytest.mark.parametrize("bucket", [1, 7])
def test_frames_made_block_by_block_equal_the_whole_playouts(monkeypatch, bucket):
    """The writer makes a long playout's frames in blocks (bounded memory): the same frames,
    stamps and order as made in one piece, the target and the error included."""
    from ilc_drivefile.record import playout as rp
    rng = np.random.default_rng(11)
    n, c, lead = 1000, 3, 64
    target = rng.standard_normal((n - 2 * lead, c))
    tl = Timeline(1_700_000_000 * 10**9, 256.0, target_samples=target.shape[0], gap_s=1.0)
    tl.place("initial", 0, n)
    sig = rp.Signals(tl, "cid", "rig", ["a", "b", "c"], ["N"] * 3, ["u", "v", "w"], ["V"] * 3, target, bucket, False)
    job = rp.PlayoutJob(1, "initial", 1, 0, tl.window_start_s(0), rng.standard_normal((n, c)),
                        rng.standard_normal((n, c)), np.float32, 1.0, "d-1", True, {"event": "playout"})
    whole, parts = _Captured(), _Captured()
    monkeypatch.setattr(rp, "FRAME_BLOCK", 10 ** 9)
    rp.write_playout(whole, sig, job)
    monkeypatch.setattr(rp, "FRAME_BLOCK", 50)
    rp.write_playout(parts, sig, job)
    assert len(parts.stamps) > 10 and len(whole.stamps) == 1
    assert list(parts.rows) == list(whole.rows) and len(whole.rows) == 4          # target, drive, response, error
    for topic in whole.rows:
        np.testing.assert_array_equal(np.concatenate(parts.rows[topic]), whole.rows[topic][0])
    np.testing.assert_array_equal(np.concatenate(parts.stamps), whole.stamps[0])
    assert parts.big == whole.big == ["/campaign/drive", "/campaign/response"]


def test_playouts_waiting_for_the_writer_are_bounded_by_bytes():
    from ilc_drivefile.record.writer import QUEUED_PLAYOUT_BYTES, queued_playouts
    assert queued_playouts(2, (5376, 3), 3, 4) == 2                          # the default campaign
    assert queued_playouts(2, (30 * 60 * 512, 24), 24, 4) == 1                # 24 x 30 min: 177 MB a playout
    assert queued_playouts(2, (10 ** 9, 24), 24, 8) == 1                      # never none
    n = QUEUED_PLAYOUT_BYTES // (2 * 6 * 4)
    assert queued_playouts(4, (n, 3), 3, 4) == 2
