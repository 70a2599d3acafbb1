"""The campaign recorder: an Observer of the campaign that writes ``campaign.mcap`` as it goes.

:class:`CampaignRecorder` takes the campaign's hooks (``playout_started``, ``playout_done``,
``playout_rejected``, ``identification_done``, ``iteration_done``) on the campaign's thread and
``log_rig_status`` / ``log_playout_result`` from ROS callback threads, places everything on
the campaign timeline (:mod:`.timeline`) under one lock, and queues the writing to a
background thread (:mod:`.worker`). ``close(result)`` ends the record and returns the dict to
merge into summary.json. No ROS subscription and no run-directory logic here: the caller wires
those (see docs/campaign_record.md, "Wiring").

An existing record at ``path`` is continued, never overwritten (``resume=None``, the default;
``True`` the same; ``False`` starts a new file): a record cut short is recovered first
(:mod:`.recover`), the file goes on where its data ends, and the timeline, playout numbers and
drive ids are taken up from its events (:mod:`.resume`). A new run directory has no record,
so this happens when a campaign is resumed in its run directory.

In a drive set, ``target_name`` (the target's name) is on every message of the record: the
headers' ``frame_id`` and a ``target`` field in every JSON message (empty outside a set).

Precision: with ``precision="float32"`` (the default) the target, drives, responses and
frames are stored at float32 precision (a 24-bit mantissa, 6e-8 relative: the precision of an RPC III
FLOATING_POINT drive file) in the messages' float64 fields, which zstd then compresses to
about half; ``"float64"`` keeps every bit and makes the record about 1.7x larger.
"""
from __future__ import annotations

import json
import os
import threading
import time
from typing import Any, Optional, Sequence

import numpy as np

from ..core.campaign import CampaignResult, IterationRecord, Observer, Playout
from ..core.frf import FrfEstimate
from .frames import DEFAULT_MAX_RATE_HZ, bucket_size
from .messages import clean, frf_arrays, header, serialize, string_msg, without_samples
from .playout import PlayoutJob, Signals, write_playout
from .timeline import Timeline
from .topics import ACCEPTED, MCAP_NAME, PROFILE
from .worker import RecordWorker

PRECISIONS = {"float32": np.float32, "float64": np.float64}


#: samples the playouts waiting for the writer may hold together, bytes (at least one playout waits)
QUEUED_PLAYOUT_BYTES = 256 * 1024 ** 2


def queued_playouts(asked: int, target_shape: tuple[int, ...], drive_channels: int, itemsize: int,
                    budget: int = QUEUED_PLAYOUT_BYTES) -> int:
    """How many finished playouts may wait for the writer: ``asked``, fewer when their copies
    (drive and response at the record's precision, the target's length) would exceed
    ``budget`` -- a 24-channel 30-minute playout is 177 MB at float32 -- and at least one."""
    samples = int(target_shape[0]) if target_shape else 0
    channels = (int(target_shape[1]) if len(target_shape) > 1 else 1) + int(drive_channels)
    per_playout = max(1, samples * channels * int(itemsize))
    return max(1, min(int(asked), int(budget // per_playout)))


class CampaignRecorder(Observer):
    """Writes the campaign record; see the module docstring and docs/campaign_record.md."""

    def __init__(self, path: str | os.PathLike, *, campaign_id: str, channel_names: Sequence[str],
                 units: Sequence[str], drive_channels: Sequence[str], drive_units: Sequence[str],
                 sample_rate: float, target: np.ndarray, parameters: dict[str, Any],
                 method: Optional[str] = None, tolerance_pct: Optional[float] = None, rig_name: str = "",
                 gap_s: float = 2.0, frame_rate_hz: float = DEFAULT_MAX_RATE_HZ, precision: str = "float32",
                 full_error: bool = False, compression_level: int = 3, max_queued_playouts: int = 2,
                 fsync: bool = True, start_time_ns: Optional[int] = None, resume: Optional[bool] = None,
                 target_name: str = "") -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"precision: must be one of {', '.join(PRECISIONS)}, got {precision!r}")
        from rig_contract.codes import PURPOSE_CODES as codes
        self._codes = codes
        self.path = os.fspath(path)
        self.campaign_id = str(campaign_id)
        self.target_name, self._named = str(target_name), ({"target": str(target_name)} if target_name else {})
        self.channel_names = [str(c) for c in channel_names]
        self.parameters = dict(parameters)
        self.method = method if method is not None else str(self.parameters.get("method", ""))
        tol = tolerance_pct if tolerance_pct is not None else self.parameters.get("tolerance_pct", float("nan"))
        self.tolerance_pct = float(tol)
        self.precision = precision
        self.frame_rate_hz = float(frame_rate_hz)
        target = np.asarray(target, dtype=np.float64)
        before = _continued(path) if resume is not False else None
        if before is not None and before.t_start_ns is not None:
            start_time_ns = int(before.t_start_ns)
            gap_s = float(before.gap_s if before.gap_s is not None else gap_s)
        t_start = start_time_ns if start_time_ns is not None else (time.time_ns() // 10**9) * 10**9
        self.timeline = Timeline(int(t_start), sample_rate, target.shape[0], gap_s)
        self.signals = Signals(self.timeline, self.campaign_id, str(rig_name), self.channel_names,
                               [str(u) for u in units], [str(c) for c in drive_channels],
                               [str(u) for u in drive_units], target, bucket_size(sample_rate, frame_rate_hz),
                               bool(full_error), self.target_name)
        self._lock = threading.RLock()
        self.max_queued_playouts = queued_playouts(max_queued_playouts, target.shape, len(drive_channels),
                                                   np.dtype(PRECISIONS[precision]).itemsize)
        self._worker = RecordWorker(path, library="ilc_drivefile.record", compression_level=compression_level,
                                    fsync=fsync, max_playouts=self.max_queued_playouts, append=before is not None)
        self._seq = 0
        self._cursor_s = 0.0                       # campaign time between playouts
        self._current: Optional[dict[str, Any]] = None
        self._last: Optional[dict[str, Any]] = None
        self._drive_ids: dict[int, str] = {}
        self._target_windows: set[int] = set()
        self._last_fault: Optional[tuple] = None
        self._frf_logged = False
        self._closed = False
        self._summary: Optional[dict[str, Any]] = None
        if before is None:
            self._write_start()
        else:
            self._take_up(before)

    def _take_up(self, before) -> None:
        """Continue a record (``resume``): its timeline, playout numbers and drive ids."""
        tl = before.timeline or {}
        self.timeline.identification_end_s = before.identification_end_s
        if tl.get("iteration_origin_s") is not None:
            self.timeline.iteration_origin_s = float(tl["iteration_origin_s"])
            self.timeline.window_s = float(tl["window_s"])
            self.timeline.record_samples = int(tl["record_samples"])
        self._seq, self._cursor_s = before.seq, before.cursor_s
        self._drive_ids, self._target_windows = dict(before.drive_ids), set(before.target_windows)
        self._frf_logged = before.frf_logged
        self._event("resumed", self._cursor_s, playouts_recorded=before.playouts, last_seq=before.seq,
                    parameters=self.parameters)
        self._checkpoint()

    # -- helpers ---------------------------------------------------------------------------
    @property
    def error(self):
        """The :class:`~ilc_drivefile.core.atomic.OutputError` that stopped the writing, if any."""
        return self._worker.error

    def _small(self, topic: str, t_s: float, data: bytes) -> None:
        ns = self.timeline.ns(t_s)
        self._worker.submit(lambda w: w.add_small(topic, ns, data))

    def _event(self, event: str, t_s: float, **fields: Any) -> None:
        self._small("/campaign/events", t_s, string_msg({"event": event, "t_s": round(t_s, 9), **self._named,
                                                         **fields}))

    def _checkpoint(self) -> None:
        self._worker.submit(lambda w: w.checkpoint())

    def _write_start(self) -> None:
        from rig_contract.convert import time_history_msg
        sig = self.signals
        info = clean({
            "campaign_id": self.campaign_id, "t_start_ns": self.timeline.t_start_ns, "gap_s": self.timeline.gap_s,
            "sample_rate": self.timeline.fs, "channel_names": self.channel_names, "units": sig.units,
            "drive_channels": sig.drive_channels, "drive_units": sig.drive_units, "rig_name": sig.rig_name,
            "target_samples": int(sig.target.shape[0]), "method": self.method, "tolerance_pct": self.tolerance_pct,
            "precision": self.precision, "frame_rate_hz": self.frame_rate_hz, "frame_bucket": sig.bucket,
            "full_error": sig.full_error, "parameters": self.parameters, **self._named})
        meta = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in info.items()}
        target = serialize(time_history_msg(
            sig.target.astype(PRECISIONS[self.precision]).astype(np.float64), sample_rate=self.timeline.fs, names=sig.channel_names, units=sig.units, kind="target",
            purpose="target", record_id=f"{self.campaign_id}-target",
            header=header(self.timeline.ns(0.0), self.target_name)))
        self._worker.submit(lambda w: w.file.add_metadata("campaign", meta))
        self._small("/campaign/parameters", 0.0, string_msg(info))
        self._small("/campaign/target", 0.0, target)
        self._checkpoint()

    def campaign_time_now_s(self) -> float:
        """Where a message arriving now goes: inside the window of the playout in progress."""
        cur = self._current
        if cur is None:
            return self._cursor_s
        elapsed = time.monotonic() - cur["wall0"]
        return cur["t0"] + min(elapsed, cur["n"] / self.timeline.fs)

    # -- Observer hooks --------------------------------------------------------------------
    def playout_started(self, purpose: str, iteration: int, drive: np.ndarray) -> None:
        with self._lock:
            if self._closed:
                return
            self._seq += 1
            n = int(np.shape(drive)[0])
            t0, fixed = self.timeline.place(purpose, iteration, n)
            if fixed:
                self._event("timeline", t0, **self.timeline.describe())
            self._current = {"purpose": purpose, "iteration": int(iteration), "t0": t0, "n": n,
                             "wall0": time.monotonic(), "seq": self._seq, "drive_id": None}
            self._event("playout_started", t0, seq=self._seq, purpose=purpose, iteration=int(iteration), samples=n)

    def playout_done(self, playout: Playout) -> None:
        if self._closed:
            return
        dtype = PRECISIONS[self.precision]
        self._worker.reserve_playout()      # outside the lock: ROS callbacks never wait on it
        # the campaign's own arrays, not copies (177 MB at float32 for 24 x 30 min): the campaign
        # never changes a played record, and it keeps the last accepted one anyway
        drive, response = np.asarray(playout.drive), np.asarray(playout.response)
        with self._lock:
            cur = self._current or {"iteration": playout.iteration, "t0": self._cursor_s, "n": drive.shape[0],
                                    "seq": self._seq, "drive_id": None}
            self._current = None
            purpose, k, seq = str(playout.purpose), int(playout.iteration), cur["seq"]
            did = cur["drive_id"] or f"{self.campaign_id}-{seq:04d}-{purpose}"
            self._cursor_s = cur["t0"] + drive.shape[0] / self.timeline.fs
            if purpose in ACCEPTED:
                self._drive_ids[k] = did
            window = -1 if purpose == "identification" else k
            with_target = window >= 0 and window not in self._target_windows
            if with_target:
                self._target_windows.add(window)
            event = {"event": "playout", "t_s": round(cur["t0"], 9), **self._named, "seq": seq, "purpose": purpose,
                     "iteration": k, "drive_id": did, "samples": int(drive.shape[0]),
                     "seconds": float(playout.seconds), "t0_s": cur["t0"], "t_start_ns": self.timeline.t_start_ns}
            job = PlayoutJob(seq, purpose, self._codes[purpose], k, cur["t0"], drive, response, dtype,
                             float(playout.seconds), did, with_target, clean(event))
            self._last = {"playout": playout, "seq": seq, "purpose": purpose, "drive_id": did, "t0": cur["t0"]}
            sig = self.signals
            self._worker.submit(lambda w: write_playout(w, sig, job), slot=True)

    def playout_rejected(self, playout: Playout) -> None:
        """The safeguard rejected the last iteration playout: say so on /campaign/events."""
        with self._lock:
            last = self._last
            if self._closed or last is None:
                return
            self._event("rejected", last["t0"], seq=last["seq"], drive_id=last["drive_id"],
                        iteration=int(playout.iteration), recorded_as=last["purpose"])

    def identification_done(self, estimate: FrfEstimate) -> None:
        with self._lock:
            if not self._closed:
                self._write_frf(estimate, self._cursor_s)
                self._checkpoint()

    def _write_frf(self, estimate: FrfEstimate, t_s: float) -> None:
        self._frf_logged = True
        for topic, data in frf_arrays(estimate).items():
            self._small(topic, t_s, data)
        f, m, a = np.shape(estimate.frf)
        self._event("identification_done", t_s, lines=f, responses=m, drives=a, averages=int(estimate.averages),
                    drive_rms=estimate.drive_rms, response_rms=estimate.response_rms)

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        from rig_contract.reports import iteration_report_msg
        with self._lock:
            if self._closed:
                return
            k = int(record.iteration)
            t = self.timeline.window_start_s(k)
            t = self._cursor_s if t is None else t
            did = self._drive_ids.get(k, "")
            msg = iteration_report_msg(
                header=header(self.timeline.ns(t), self.target_name), campaign_id=self.campaign_id, method=self.method,
                iteration=k,
                drive_id=did, channel_names=self.channel_names, rms_error_pct=record.rms_error_pct,
                gain=float(record.gain), tolerance_pct=self.tolerance_pct, accepted=bool(record.accepted),
                converged=bool(converged), playouts=record.playouts)
            self._small("/campaign/iteration_report", t, serialize(msg))
            self._event("iteration_done", t, iteration=k, rms_error_pct=record.rms_error_pct, gain=record.gain,
                        accepted=record.accepted, converged=converged, drive_id=did)
            self._checkpoint()

    # -- ROS side (any thread) ---------------------------------------------------------------
    def log_rig_status(self, msg: Any) -> None:
        """A rig_msgs/RigStatus as received; a trip or fault also goes on /campaign/events."""
        with self._lock:
            if self._closed:
                return
            t = self.campaign_time_now_s()
            ns = self.timeline.ns(t)
            self._worker.submit(lambda w: w.add_small("/rig/status", ns, serialize(msg)))
            if msg.state in (2, 3):   # STATE_TRIPPED, STATE_FAULT
                key = (msg.state, msg.reason, msg.channel, msg.drive_id)
                if key != self._last_fault:
                    self._last_fault = key
                    self._event("interlock" if msg.state == 2 else "fault", t, source="rig/status",
                                drive_id=msg.drive_id, channel=msg.channel, reason=msg.reason)
                    self._checkpoint()
            else:
                self._last_fault = None

    def log_playout_result(self, drive_msg: Any, result_msg: Any) -> None:
        """The drive as published and the rig's PlayoutResult (the ROS rig's ``on_result`` hook).

        A completed playout's samples are left out (they are on /campaign/drive and
        /campaign/response); a tripped, rejected or aborted one keeps them, its only copy.
        """
        with self._lock:
            if self._closed:
                return
            cur = self._current
            t = cur["t0"] if cur is not None else self._cursor_s
            if cur is not None:
                cur["drive_id"] = str(drive_msg.id)
            ns = self.timeline.ns(t)
            keep = result_msg.result != 0
            drive, result = (drive_msg, result_msg) if keep else (without_samples(drive_msg),
                                                                  without_samples(result_msg))
            self._worker.submit(lambda w: (w.add_small("/rig/drive", ns, serialize(drive)),
                                           w.add_small("/rig/playout_result", ns, serialize(result))))
            if keep:
                from rig_contract.codes import RESULT_NAMES
                self._event("interlock" if result_msg.result == 1 else "playout_failed", t,
                            source="rig/playout_result", drive_id=result_msg.drive_id,
                            result=RESULT_NAMES.get(result_msg.result, str(result_msg.result)),
                            channel=result_msg.channel, reason=result_msg.reason,
                            samples_played=int(result_msg.samples_played))
            self._checkpoint()

    # -- end -------------------------------------------------------------------------------
    def drain(self, timeout: Optional[float] = None) -> bool:
        """Wait until everything recorded so far is in the file (checkpointed); False on timeout."""
        self._checkpoint()
        return self._worker.drain(timeout)

    def close(self, result: Optional[CampaignResult] = None) -> dict[str, Any]:
        """Write what is queued, the last events, the summary and the footer; returns the dict
        to merge into summary.json (under ``mcap``). Idempotent."""
        with self._lock:
            if self._closed:
                return dict(self._summary or {})
            cur, self._current = self._current, None
            if cur is not None:   # a playout started and never came back: the rig failed or tripped on it
                self._event("playout_failed", cur["t0"], source="campaign", seq=cur["seq"], purpose=cur["purpose"],
                            iteration=cur["iteration"], drive_id=cur["drive_id"] or "",
                            reason=result.stop_reason if result is not None else "campaign ended")
            fields: dict[str, Any] = {}
            if result is not None:
                if result.estimate is not None and not self._frf_logged:
                    self._write_frf(result.estimate, 0.0)   # an identification reused, not played
                fields = {"converged": bool(result.converged), "failed": bool(result.failed),
                          "stop_reason": result.stop_reason, "playouts": dict(result.playouts)}
            self._event("campaign_closed", self._cursor_s, **fields)
            self._closed = True
        self._worker.close()
        self._summary = self.summary()
        return dict(self._summary)

    def summary(self) -> dict[str, Any]:
        """File name, time base and message counts per topic (what goes into summary.json)."""
        out: dict[str, Any] = {"file": os.path.basename(self.path) or MCAP_NAME, "profile": PROFILE,
                               "t_start_ns": self.timeline.t_start_ns,
                               "iteration_origin_s": self.timeline.iteration_origin_s,
                               "window_s": self.timeline.window_s, "precision": self.precision,
                               "frame_rate_hz": self.frame_rate_hz, "frame_bucket": self.signals.bucket,
                               "messages": dict(sorted(self._worker.counts.items()))}
        try:
            out["bytes"] = os.path.getsize(self.path)
        except OSError:
            pass
        if self._worker.error is not None:
            out["error"] = str(self._worker.error)
        return out

    def __enter__(self) -> "CampaignRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _continued(path: str | os.PathLike):
    """The recorded state of an existing record to continue (recovered first when cut short),
    or None when there is none."""
    from ..core.atomic import OutputError
    from .reader import RecordError
    from .recover import is_complete, recover
    from .resume import recorded_state
    if not os.path.exists(path) or os.path.getsize(path) == 0:
        return None
    try:
        if not is_complete(path):
            recover(path)
        return recorded_state(path)
    except RecordError as exc:
        raise OutputError(path, f"cannot continue the record: {exc}") from None
