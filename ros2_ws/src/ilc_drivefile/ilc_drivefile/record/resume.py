"""Continuing a campaign record when a campaign is resumed: what the record already holds.

A resumed campaign (``iterate resume:=<run>``) goes on in the same ``campaign.mcap``: a record
cut short is first recovered (:mod:`.recover`), then the file is continued where its data
ends (:class:`~.mcapfile.McapFile` with ``append``), and the recorder takes up its timeline,
playout numbers and drive ids from the record's own events (:func:`recorded_state`), so the
resumed playouts land in the windows of their iterations as if nothing had happened.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Optional

from .reader import record_events
from .topics import ACCEPTED


@dataclass
class RecordedState:
    """The recorder's state as the record's events tell it."""

    t_start_ns: Optional[int] = None
    gap_s: Optional[float] = None
    identification_end_s: float = 0.0
    timeline: Optional[dict[str, Any]] = None
    seq: int = 0
    cursor_s: float = 0.0
    drive_ids: dict[int, str] = field(default_factory=dict)
    target_windows: set[int] = field(default_factory=set)
    frf_logged: bool = False
    playouts: int = 0


def _apply(rs: RecordedState, e: dict[str, Any], fs: float, gap: float) -> None:
    kind = e.get("event")
    if kind == "timeline":
        rs.timeline = e
    elif kind == "playout_started":
        rs.seq = max(rs.seq, int(e.get("seq") or 0))
    elif kind == "identification_done":
        rs.frf_logged = True
    elif kind == "playout":
        rs.playouts += 1
        rs.seq = max(rs.seq, int(e.get("seq") or 0))
        t0, n, k = float(e["t0_s"]), int(e["samples"]), int(e["iteration"])
        rs.cursor_s = max(rs.cursor_s, t0 + n / fs)
        if e.get("purpose") == "identification":
            rs.identification_end_s = max(rs.identification_end_s, t0 + math.ceil(n / fs + gap))
        else:
            rs.target_windows.add(k)
        if e.get("purpose") in ACCEPTED:
            rs.drive_ids[k] = str(e.get("drive_id", ""))


def recorded_state(path: str | os.PathLike) -> RecordedState:
    """Read the parameters and events of a (complete or cut short) record."""
    rs = RecordedState()
    events, params, _ = record_events(path)
    fs = float(params.get("sample_rate") or 1.0)
    gap = float(params.get("gap_s") or 2.0)
    rs.t_start_ns = params.get("t_start_ns")
    rs.gap_s = params.get("gap_s")
    for e in events:
        _apply(rs, e, fs, gap)
    return rs
