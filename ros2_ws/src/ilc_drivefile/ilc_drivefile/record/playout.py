"""One playout written to the record: its full-rate TimeHistory messages and decimated frames.

Runs on the writer thread (:mod:`.worker`). A playout gives, in this order, so that the
``playout`` event at the end means everything before it is complete:

1. the min/max frames (:mod:`.frames`) of the drive, the response and, for a playout of
   the target, the error (target minus response) and the target itself (once per
   iteration window), interleaved by time on the frame topics of its purpose, made
   :data:`FRAME_BLOCK` samples at a time;
2. ``/campaign/drive`` and ``/campaign/response``: one ``rig_msgs/TimeHistory`` each with
   every sample (and ``/campaign/error`` when full errors are asked for);
3. the ``playout`` event, then a checkpoint (summary, footer, fsync).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from . import cdr
from .frames import envelope
from .messages import string_msg
from .timeline import Timeline
from .topics import frame_topic
from .worker import RecordWorker


@dataclass
class PlayoutJob:
    """A finished playout as the writer thread needs it (arrays owned by the job)."""

    seq: int
    purpose: str                  # final: identification, initial, estimating, iteration, rejected
    purpose_code: int
    iteration: int
    t0_s: float
    drive: np.ndarray             # as played: the campaign's own array (it never changes a played record)
    response: np.ndarray
    dtype: Any                    # the record's precision (float32 or float64), applied as written
    seconds: float
    drive_id: str
    with_target: bool             # also the target frames (first playout of its window)
    event: dict[str, Any]


@dataclass
class Signals:
    """What every playout shares: names, units, the target and how to decimate."""

    timeline: Timeline
    campaign_id: str
    rig_name: str
    channel_names: Sequence[str]
    units: Sequence[str]
    drive_channels: Sequence[str]
    drive_units: Sequence[str]
    target: np.ndarray
    bucket: int
    full_error: bool
    frame_id: str = ""            # every message's header.frame_id: the target's name in a drive set, else empty

    def target_played(self, n: int, dtype) -> np.ndarray:
        """The target over a played record of ``n`` samples (zero in the lead-in and lead-out)."""
        return self.target_rows(0, n, n, dtype)

    def target_rows(self, a: int, b: int, n: int, dtype) -> np.ndarray:
        """Rows ``a:b`` of :meth:`target_played` ``(n, dtype)``, made without the rest."""
        out = np.zeros((b - a, self.target.shape[1]), dtype=dtype)
        lead = self.timeline.lead_samples(n)
        m = min(self.target.shape[0], n - lead)
        lo, hi = max(a, lead), min(b, lead + m)
        if hi > lo:
            out[lo - a:hi - a] = self.target[lo - lead:hi - lead]
        return out


#: samples of a playout whose frames are made at a time (rounded to whole buckets): the
#: target and error rows of a block are the only record-shaped temporaries (a few MB, where a
#: 24-channel 30-minute playout's error and target would be 177 MB at float32)
FRAME_BLOCK = 65536


def write_playout(w: RecordWorker, sig: Signals, job: PlayoutJob) -> None:
    """Write one playout (see the module docstring); the frames block by block."""
    n = job.drive.shape[0]
    with_error = job.purpose != "identification" and job.response.shape[1] == sig.target.shape[1]
    kinds = [k for k, on in (("target", with_error and job.with_target), ("drive", True), ("response", True),
                             ("error", with_error)) if on]
    step = max(1, sig.bucket) * max(1, FRAME_BLOCK // max(1, sig.bucket))
    for a in range(0, n, step):
        b = min(n, a + step)
        block = {"drive": job.drive[a:b].astype(job.dtype), "response": job.response[a:b].astype(job.dtype)}
        if with_error:
            target = sig.target_rows(a, b, n, job.dtype)
            block["error"] = target - block["response"]
            block["target"] = target
        rows = []
        pos = np.zeros(0)
        for kind in kinds:
            pos, values = envelope(block[kind], sig.bucket)
            pos = pos + a
            stamps = sig.timeline.sample_ns(job.t0_s, pos)
            rows.append((frame_topic(job.purpose, kind), cdr.sample_frames(
                stamps, values, drive_id=job.drive_id, iteration=job.iteration, frame_id=sig.frame_id)))
        if rows:
            w.add_rows(rows, sig.timeline.sample_ns(job.t0_s, pos))
        del block, rows
    t0_ns = sig.timeline.ns(job.t0_s)
    full = [("/campaign/drive", job.drive, sig.drive_channels, sig.drive_units, 0, job.drive_id),
            ("/campaign/response", job.response, sig.channel_names, sig.units, 1, job.drive_id)]
    if with_error and sig.full_error:
        error = sig.target_played(n, job.dtype) - job.response.astype(job.dtype)
        full.append(("/campaign/error", error, sig.channel_names, sig.units, 1, job.drive_id + "/error"))
    for topic, data, names, units, kind, rid in full:
        size, buffers = cdr.time_history(
            stamp_ns=t0_ns, record_id=rid, rig_name=sig.rig_name, kind=kind, purpose=job.purpose_code,
            iteration=job.iteration, sample_rate=sig.timeline.fs, names=list(names), units=list(units), data=data,
            precision=job.dtype, frame_id=sig.frame_id)
        w.add_big(topic, t0_ns, size, buffers)
    w.add_small("/campaign/events", t0_ns, string_msg(job.event))
    w.checkpoint()
