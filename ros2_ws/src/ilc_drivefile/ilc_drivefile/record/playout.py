"""One playout written to the record: its full-rate TimeHistory messages and decimated frames.

Runs on the writer thread (:mod:`.worker`). A playout gives, in this order, so that the
``playout`` event at the end means everything before it is complete:

1. the min/max frames (:mod:`.frames`) of the drive, the response and, for a playout of
   the target, the error (target minus response) and the target itself (once per
   iteration window), interleaved by time on the frame topics of its purpose;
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
    drive: np.ndarray             # as played, float32 or float64 (the record's precision)
    response: np.ndarray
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

    def target_played(self, n: int, dtype) -> np.ndarray:
        """The target over a played record of ``n`` samples (zero in the lead-in and lead-out)."""
        ext = np.zeros((n, self.target.shape[1]), dtype=dtype)
        lead = self.timeline.lead_samples(n)
        m = min(self.target.shape[0], n - lead)
        ext[lead:lead + m] = self.target[:m]
        return ext


def write_playout(w: RecordWorker, sig: Signals, job: PlayoutJob) -> None:
    """Write one playout (see the module docstring)."""
    n = job.drive.shape[0]
    error: Optional[np.ndarray] = None
    signals = {"drive": job.drive, "response": job.response}
    if job.purpose != "identification" and job.response.shape[1] == sig.target.shape[1]:
        target = sig.target_played(n, job.response.dtype)
        error = target - job.response
        signals["error"] = error
        if job.with_target:
            signals["target"] = target
    rows = []
    pos = np.zeros(0)
    for kind in ("target", "drive", "response", "error"):
        if kind in signals:
            pos, values = envelope(signals[kind], sig.bucket)
            stamps = sig.timeline.sample_ns(job.t0_s, pos)
            rows.append((frame_topic(job.purpose, kind), cdr.sample_frames(
                stamps, values, drive_id=job.drive_id, iteration=job.iteration)))
    if rows:
        w.add_rows(rows, sig.timeline.sample_ns(job.t0_s, pos))
    t0_ns = sig.timeline.ns(job.t0_s)
    full = [("/campaign/drive", job.drive, sig.drive_channels, sig.drive_units, 0, job.drive_id),
            ("/campaign/response", job.response, sig.channel_names, sig.units, 1, job.drive_id)]
    if error is not None and sig.full_error:
        full.append(("/campaign/error", error, sig.channel_names, sig.units, 1, job.drive_id + "/error"))
    for topic, data, names, units, kind, rid in full:
        size, buffers = cdr.time_history(
            stamp_ns=t0_ns, record_id=rid, rig_name=sig.rig_name, kind=kind, purpose=job.purpose_code,
            iteration=job.iteration, sample_rate=sig.timeline.fs, names=list(names), units=list(units), data=data)
        w.add_big(topic, t0_ns, size, buffers)
    w.add_small("/campaign/events", t0_ns, string_msg(job.event))
    w.checkpoint()
