"""The campaign record: every playout, the FRF, the reports, the rig status, in one MCAP file.

Written the way rosbag2's MCAP storage writes a bag, so Foxglove and ``ros2 bag`` read it:
profile ``ros2``, one schema per message type with encoding ``ros2msg`` (the ``.msg``
definition with its dependencies, see :func:`message_definition`) and ``cdr`` messages
serialized from the real ROS types (``rclpy.serialization.serialize_message``).

The file is chunked and zstd-compressed, and written as the campaign goes: the chunk in
progress is closed, flushed and fsync'ed after every playout, so a crash (even SIGKILL)
loses at most the playout being written and every completed chunk stays readable.

Time base. Every message (its MCAP log time and, where it has one, its header stamp) is
placed on a *campaign timeline* that starts at ``t_start`` (the wall clock second the log
was opened) so that Foxglove's Plot panel draws each playout on a window of its own:

* the identification playout occupies ``[0, T_id + gap)``;
* iteration ``k`` (k = 0 is the initial drive) occupies
  ``[t_iter + k*W, t_iter + (k+1)*W)`` with ``W = ceil(T_rec + gap)`` seconds, ``T_rec``
  the played record length (target plus lead-in/out) and ``t_iter`` the end of the
  identification window. Sample ``i`` of a playout is stamped ``t0 + i/fs``.

The numbers (``t_start_ns``, ``iteration_origin_s``, ``window_s``) are published on
``/campaign/events`` (event ``timeline``) and in each ``/campaign/iteration_report`` (whose
stamp is the start of its window). See docs/campaign_record.md for the topics.
"""
from __future__ import annotations

import json
import math
import os
import re
import threading
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from .core.campaign import CampaignResult, IterationRecord, Observer, Playout
from .core.frf import FrfEstimate

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
DELIMITER = "=" * 80 + "\n"
MCAP_NAME = "campaign.mcap"

# rosbag2_storage_mcap's rule: a field type at the start of a line, primitives excluded
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string", "wstring"}

PURPOSE_CODES = {"identification": 1, "initial": 2, "estimating": 3, "iteration": 4, "rejected": 5, "target": 10}
PURPOSE_NAMES = {v: k for k, v in PURPOSE_CODES.items()}

# topic -> ROS type (the record's table of contents; docs/campaign_record.md explains each)
TOPICS: dict[str, str] = {
    "/campaign/parameters": "std_msgs/msg/String",
    "/campaign/events": "std_msgs/msg/String",
    "/campaign/target": "rig_msgs/msg/TimeHistory",
    "/campaign/drive": "rig_msgs/msg/TimeHistory",
    "/campaign/response": "rig_msgs/msg/TimeHistory",
    "/campaign/error": "rig_msgs/msg/TimeHistory",
    "/campaign/iteration_report": "rig_msgs/msg/IterationReport",
    "/campaign/frf": "std_msgs/msg/Float64MultiArray",
    "/campaign/frf_freqs": "std_msgs/msg/Float64MultiArray",
    "/campaign/coherence": "std_msgs/msg/Float64MultiArray",
    "/rig/status": "rig_msgs/msg/RigStatus",
    "/rig/drive": "rig_msgs/msg/TimeHistory",
    "/rig/playout_result": "rig_msgs/msg/PlayoutResult",
}
# per-sample frames (rig_msgs/SampleFrame): accepted playouts (initial, iteration) on the
# main topics, the others under their purpose
FRAME_KINDS = ("target", "drive", "response", "error")
for _kind in FRAME_KINDS:
    TOPICS[f"/campaign/{_kind}_frames"] = "rig_msgs/msg/SampleFrame"
for _purpose, _kinds in (("identification", ("drive", "response")), ("estimating", ("drive", "response", "error")),
                         ("rejected", ("drive", "response", "error"))):
    for _kind in _kinds:
        TOPICS[f"/campaign/{_purpose}/{_kind}_frames"] = "rig_msgs/msg/SampleFrame"


def frame_topic(purpose: str, kind: str) -> str:
    """The SampleFrame topic of one signal kind of a playout of ``purpose``."""
    if purpose in ("initial", "iteration") or kind == "target":
        return f"/campaign/{kind}_frames"
    return f"/campaign/{purpose}/{kind}_frames"


# -- ros2msg schemas ---------------------------------------------------------------------------
def _split_type(type_name: str) -> tuple[str, str]:
    m = re.match(r"^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$", type_name)
    if not m:
        raise ValueError(f"invalid message type name {type_name!r} (expected pkg/Type or pkg/msg/Type)")
    return m.group(1), m.group(2)


def _msg_file(package: str, name: str) -> Path:
    """share/<package>/msg/<name>.msg from the ament index (AMENT_PREFIX_PATH)."""
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory(package))
    except Exception:  # no ament index: look along AMENT_PREFIX_PATH by hand
        share = None
        for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
            if prefix and (Path(prefix) / "share" / package).is_dir():
                share = Path(prefix) / "share" / package
                break
        if share is None:
            raise LookupError(f"package {package!r} not found in the ament index") from None
    path = share / "msg" / f"{name}.msg"
    if not path.is_file():
        raise LookupError(f"no message definition {path}")
    return path


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text as ``pkg/Type``, sorted (rosbag2's std::set)."""
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        if "/" not in t:
            t = "std_msgs/Header" if t == "Header" else f"{package}/{t}"
        deps.add(t)
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of a type, as rosbag2's MCAP storage builds it.

    The top-level definition first, then for each non-primitive dependency not yet written
    (depth first, each definition's dependencies in sorted order, recursively down to
    std_msgs/Header and builtin_interfaces/Time) a newline, a line of exactly 80 ``=``, a
    line ``MSG: pkg/Type`` and its definition. The text ends with a newline.
    """
    seen: set[str] = set()

    def append(name: str) -> str:
        package, short = _split_type(name)
        text = _msg_file(package, short).read_text(encoding="utf-8")
        out = text
        for dep in msg_dependencies(text, package):
            dep_pkg, dep_short = _split_type(dep)
            key = f"{dep_pkg}/{dep_short}"
            if key in seen:
                continue
            seen.add(key)
            out += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep)
        return out

    result = append(type_name)
    return result if result.endswith("\n") else result + "\n"


def _ros_class(type_name: str):
    package, short = _split_type(type_name)
    import importlib
    return getattr(importlib.import_module(f"{package}.msg"), short)


def _f64(values: np.ndarray):
    from rig_contract.convert import float64_array
    return float64_array(values)


# -- the logger ----------------------------------------------------------------------------
class McapCampaignLogger(Observer):
    """Observer that writes the campaign record (see the module docstring for the time base).

    ``target`` is the target section (samples x response channels); the played records are
    longer by the lead-in and lead-out, the target is zero there (as the runner does).
    ``log_rig_status`` and ``log_playout_result`` may be called from another thread (ROS
    callbacks): every write holds one lock.
    """

    def __init__(self, path: str | os.PathLike, *, campaign_id: str, channel_names: Sequence[str],
                 units: Sequence[str], drive_channels: Sequence[str], drive_units: Sequence[str],
                 sample_rate: float, target: np.ndarray, parameters: dict[str, Any],
                 method: Optional[str] = None, tolerance_pct: Optional[float] = None,
                 gap_s: float = 2.0, chunk_size: int = 1 << 20, compression: str = "zstd",
                 fsync: bool = True, start_time_ns: Optional[int] = None) -> None:
        from mcap.writer import CompressionType, Writer
        from rclpy.serialization import serialize_message

        self._serialize = serialize_message
        self.path = Path(path)
        self.campaign_id = str(campaign_id)
        self.channel_names = [str(c) for c in channel_names]
        self.units = [str(u) for u in units]
        self.drive_channels = [str(c) for c in drive_channels]
        self.drive_units = [str(u) for u in drive_units]
        self.fs = float(sample_rate)
        self.target = np.asarray(target, dtype=np.float64)
        self.parameters = dict(parameters)
        self.method = method if method is not None else str(self.parameters.get("method", ""))
        tol = tolerance_pct if tolerance_pct is not None else self.parameters.get("tolerance_pct", float("nan"))
        self.tolerance_pct = float(tol)
        self.gap_s = float(gap_s)
        self.fsync = fsync
        self.t_start_ns = int(start_time_ns if start_time_ns is not None else (time.time_ns() // 10**9) * 10**9)

        self._lock = threading.RLock()
        self._fh = open(self.path, "wb")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self._writer = Writer(self._fh, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile=PROFILE, library="ilc_drivefile.mcap_log")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._classes: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._closed = False

        # timeline
        self._ident_end_s = 0.0           # end of the identification windows so far
        self._iter_origin_s: Optional[float] = None
        self._window_s: Optional[float] = None
        self._record_samples: Optional[int] = None
        self._cursor_s = 0.0              # campaign time "now" between playouts
        self._current: Optional[dict[str, Any]] = None   # the playout in progress
        self._pending: Optional[dict[str, Any]] = None   # an iteration playout not yet confirmed
        self._playout_count = 0
        self._rig_drive_id: Optional[str] = None
        self._target_logged_for: set[int] = set()
        self._drive_ids: dict[int, str] = {}
        self._frf_logged = False

        self._write_parameters()

    # -- low level ------------------------------------------------------------------------
    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            type_name = TOPICS[topic]
            sid = self._schemas.get(type_name)
            if sid is None:
                sid = self._writer.register_schema(type_name, SCHEMA_ENCODING,
                                                   message_definition(type_name).encode("utf-8"))
                self._schemas[type_name] = sid
            # an empty YAML sequence, not "": rosbag2 parses this string as a YAML list of QoS
            # profiles (and then uses its defaults), while "" is no list at all
            cid = self._writer.register_channel(topic, MESSAGE_ENCODING, sid,
                                                metadata={"offered_qos_profiles": "[]"})
            self._channels[topic] = cid
        return cid

    def _cls(self, topic: str):
        type_name = TOPICS[topic]
        cls = self._classes.get(type_name)
        if cls is None:
            cls = self._classes[type_name] = _ros_class(type_name)
        return cls

    def _ns(self, t_s: float) -> int:
        return self.t_start_ns + int(round(t_s * 1e9))

    def _stamp(self, t_s: float):
        from builtin_interfaces.msg import Time
        ns = self._ns(t_s)
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    def _header(self, t_s: float, frame_id: str = ""):
        from std_msgs.msg import Header
        return Header(stamp=self._stamp(t_s), frame_id=frame_id)

    def _write(self, topic: str, msg: Any, t_s: float) -> None:
        self._write_raw(topic, self._serialize(msg), self._ns(t_s))

    def _write_raw(self, topic: str, data: bytes, log_ns: int) -> None:
        cid = self._channel(topic)
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        self._writer.add_message(channel_id=cid, log_time=log_ns, data=data, publish_time=log_ns, sequence=seq)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _event(self, event: str, t_s: float, **fields: Any) -> None:
        from std_msgs.msg import String
        payload = _clean({"event": event, "t_s": round(t_s, 9), **fields})
        self._write("/campaign/events", String(data=json.dumps(payload, allow_nan=False)), t_s)

    def flush(self) -> None:
        """Close the chunk in progress and push it to disk (fsync unless disabled)."""
        with self._lock:
            if self._closed:
                return
            self._writer.flush()
            self._fh.flush()
            if self.fsync:
                os.fsync(self._fh.fileno())

    # -- parameters, target ----------------------------------------------------------------
    def _write_parameters(self) -> None:
        from std_msgs.msg import String
        from rig_contract.convert import time_history_msg
        info = {
            "campaign_id": self.campaign_id, "t_start_ns": self.t_start_ns, "gap_s": self.gap_s,
            "sample_rate": self.fs, "channel_names": self.channel_names, "units": self.units,
            "drive_channels": self.drive_channels, "drive_units": self.drive_units,
            "target_samples": int(self.target.shape[0]), "method": self.method,
            "tolerance_pct": self.tolerance_pct, "parameters": self.parameters,
        }
        with self._lock:
            info = _clean(info)
            self._writer.add_metadata("campaign", {k: (v if isinstance(v, str) else json.dumps(v))
                                                   for k, v in info.items()})
            self._write("/campaign/parameters", String(data=json.dumps(info, allow_nan=False)), 0.0)
            self._write("/campaign/target", time_history_msg(
                self.target, sample_rate=self.fs, names=self.channel_names, units=self.units, kind=2,
                purpose="target", record_id=f"{self.campaign_id}-target", header=self._header(0.0)), 0.0)
            self.flush()

    # -- timeline ------------------------------------------------------------------------
    def _window_start(self, purpose: str, iteration: int, n_samples: int) -> float:
        if purpose == "identification":
            t0 = self._ident_end_s
            self._ident_end_s = t0 + math.ceil(n_samples / self.fs + self.gap_s)
            return t0
        if self._iter_origin_s is None:
            self._iter_origin_s = self._ident_end_s
            self._record_samples = n_samples
            self._window_s = float(math.ceil(n_samples / self.fs + self.gap_s))
            self._event("timeline", self._iter_origin_s, t_start_ns=self.t_start_ns,
                        iteration_origin_s=self._iter_origin_s, window_s=self._window_s,
                        record_samples=n_samples, lead_samples=self._lead(n_samples), sample_rate=self.fs)
        return self._iter_origin_s + max(iteration, 0) * self._window_s

    def window_start_s(self, iteration: int) -> Optional[float]:
        """Campaign time (s from t_start) of iteration k's window, once known."""
        if self._iter_origin_s is None:
            return None
        return self._iter_origin_s + iteration * self._window_s

    def _lead(self, n: int) -> int:
        return max(0, (n - self.target.shape[0]) // 2)

    def _target_ext(self, n: int) -> np.ndarray:
        ext = np.zeros((n, self.target.shape[1]))
        lead = self._lead(n)
        m = min(self.target.shape[0], n - lead)
        ext[lead:lead + m] = self.target[:m]
        return ext

    def campaign_time_now_s(self) -> float:
        """Where a message arriving now goes: inside the window of the playout in progress."""
        cur = self._current
        if cur is None:
            return self._cursor_s
        elapsed = time.monotonic() - cur["wall0"]
        return cur["t0"] + min(elapsed, cur["n"] / self.fs)

    # -- Observer hooks --------------------------------------------------------------------
    def playout_started(self, purpose: str, iteration: int, drive: np.ndarray) -> None:
        with self._lock:
            if self._pending is not None:
                # an accepted step is followed by its iteration_done; another playout instead
                # means the runner's safeguard rejected it (and plays the step again, halved)
                self._emit_playout(self._pending, "rejected")
                self._pending = None
            self._playout_count += 1
            n = int(np.asarray(drive).shape[0])
            t0 = self._window_start(purpose, iteration, n)
            self._current = {"purpose": purpose, "iteration": int(iteration), "t0": t0, "n": n,
                             "wall0": time.monotonic(), "seq": self._playout_count}
            self._rig_drive_id = None
            self._event("playout_started", t0, seq=self._playout_count, purpose=purpose,
                        iteration=int(iteration), samples=n)

    def playout_done(self, playout: Playout) -> None:
        with self._lock:
            cur = self._current or {"purpose": playout.purpose, "iteration": playout.iteration,
                                    "t0": self._cursor_s, "n": playout.drive.shape[0],
                                    "seq": self._playout_count}
            self._current = None
            seq = cur["seq"]
            rec = {
                "seq": seq, "purpose": playout.purpose, "iteration": int(playout.iteration), "t0": cur["t0"],
                "drive": np.asarray(playout.drive, dtype=np.float64),
                "response": np.asarray(playout.response, dtype=np.float64), "seconds": float(playout.seconds),
                "drive_id": self._rig_drive_id or f"{self.campaign_id}-{seq:04d}-{playout.purpose}",
            }
            self._cursor_s = cur["t0"] + rec["drive"].shape[0] / self.fs
            if playout.purpose == "iteration":
                # a rejected step is known only by what comes next (same iteration played
                # again, or the end): hold it until then (computation only, no rig time)
                self._pending = rec
                return
            self._emit_playout(rec, playout.purpose)

    def playout_rejected(self, playout: Playout) -> None:
        """The runner's word that the last iteration playout was rejected by the safeguard."""
        with self._lock:
            if self._pending is not None:
                self._emit_playout(self._pending, "rejected")
                self._pending = None

    def _emit_playout(self, rec: dict[str, Any], purpose: str) -> None:
        from rig_msgs.msg import SampleFrame, TimeHistory
        from rig_contract.convert import time_history_msg
        t0, k, drive, response = rec["t0"], rec["iteration"], rec["drive"], rec["response"]
        n = drive.shape[0]
        did = rec["drive_id"]
        if purpose in ("initial", "iteration"):
            self._drive_ids[k] = did
        hdr = self._header(t0)
        self._write("/campaign/drive", time_history_msg(
            drive, sample_rate=self.fs, names=self.drive_channels, units=self.drive_units,
            kind=TimeHistory.KIND_DRIVE, purpose=purpose, iteration=k, record_id=did, header=hdr), t0)
        self._write("/campaign/response", time_history_msg(
            response, sample_rate=self.fs, names=self.channel_names, units=self.units,
            kind=TimeHistory.KIND_RESPONSE, purpose=purpose, iteration=k, record_id=did, header=hdr), t0)
        signals = {"drive": drive, "response": response}
        if purpose != "identification" and response.shape[1] == self.target.shape[1]:
            target_ext = self._target_ext(n)
            error = target_ext - response
            self._write("/campaign/error", time_history_msg(
                error, sample_rate=self.fs, names=self.channel_names, units=self.units,
                kind=TimeHistory.KIND_RESPONSE, purpose=purpose, iteration=k, record_id=f"{did}/error",
                header=hdr), t0)
            signals["error"] = error
            if k not in self._target_logged_for:
                self._target_logged_for.add(k)
                signals["target"] = target_ext
        frame = SampleFrame(drive_id=did, iteration=k)
        serialize = self._serialize
        stamp = frame.header.stamp
        times = self._ns(t0) + np.round(np.arange(n) * (1e9 / self.fs)).astype(np.int64)
        secs = (times // 10**9).tolist()
        nsecs = (times % 10**9).tolist()
        tlist = times.tolist()
        for kind in FRAME_KINDS:
            if kind not in signals:
                continue
            topic = frame_topic(purpose, kind)
            rows = signals[kind].tolist()
            for i in range(n):
                stamp.sec = secs[i]
                stamp.nanosec = nsecs[i]
                frame.values = rows[i]
                self._write_raw(topic, serialize(frame), tlist[i])
        self._event("playout", t0, seq=rec["seq"], purpose=purpose, iteration=k, drive_id=did, samples=n,
                    seconds=rec["seconds"], t0_s=t0, t_start_ns=self.t_start_ns)
        self.flush()

    def identification_done(self, estimate: FrfEstimate) -> None:
        with self._lock:
            self._write_frf(estimate, self._cursor_s)
            self.flush()

    def _write_frf(self, estimate: FrfEstimate, t: float) -> None:
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout
        self._frf_logged = True
        frf = np.asarray(estimate.frf)
        f, m, a = frf.shape
        parts = np.stack([frf.real, frf.imag], axis=-1)          # (F, M, N, 2)

        def layout(dims: list[tuple[str, int]]) -> MultiArrayLayout:
            stride = 1
            for _, size in dims:
                stride *= size
            strides = []
            for _, size in dims:
                strides.append(stride)
                stride //= size
            return MultiArrayLayout(dim=[MultiArrayDimension(label=lab, size=size, stride=s)
                                         for (lab, size), s in zip(dims, strides)], data_offset=0)

        self._write("/campaign/frf", Float64MultiArray(
            layout=layout([("frequency", f), ("response", m), ("drive", a), ("re_im", 2)]),
            data=_f64(parts)), t)
        self._write("/campaign/frf_freqs", Float64MultiArray(
            layout=layout([("frequency", f)]), data=_f64(estimate.freqs)), t)
        self._write("/campaign/coherence", Float64MultiArray(
            layout=layout([("frequency", f), ("response", m)]), data=_f64(estimate.coherence)), t)
        self._event("identification_done", t, lines=f, responses=m, drives=a, averages=int(estimate.averages),
                    drive_rms=estimate.drive_rms, response_rms=estimate.response_rms)

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        from rig_msgs.msg import IterationReport
        with self._lock:
            if self._pending is not None:
                if self._pending["iteration"] == record.iteration:
                    self._emit_playout(self._pending, "iteration")
                else:
                    self._emit_playout(self._pending, "rejected")
                self._pending = None
            k = int(record.iteration)
            t = self.window_start_s(k)
            t = self._cursor_s if t is None else t
            pl = record.playouts
            msg = IterationReport(
                header=self._header(t), campaign_id=self.campaign_id, method=self.method, iteration=k,
                drive_id=self._drive_ids.get(k, ""), channel_names=self.channel_names,
                rms_error_pct=[float(v) for v in record.rms_error_pct], max_rms_error_pct=record.max_rms_error_pct,
                gain=float(record.gain), tolerance_pct=self.tolerance_pct, accepted=bool(record.accepted),
                converged=bool(converged), playouts_identification=int(pl.get("identification", 0)),
                playouts_initial=int(pl.get("initial", 0)), playouts_estimating=int(pl.get("estimating", 0)),
                playouts_iteration=int(pl.get("iteration", 0)), playouts_rejected=int(pl.get("rejected", 0)),
                playouts_total=int(sum(v for p, v in pl.items() if p != "identification")))
            self._write("/campaign/iteration_report", msg, t)
            self._event("iteration_done", t, iteration=k, rms_error_pct=record.rms_error_pct,
                        gain=record.gain, accepted=record.accepted, converged=converged,
                        drive_id=self._drive_ids.get(k, ""))
            self.flush()

    # -- ROS side --------------------------------------------------------------------------
    def log_rig_status(self, msg) -> None:
        """A rig_msgs/RigStatus as received; a trip or fault also goes on /campaign/events."""
        with self._lock:
            if self._closed:
                return
            t = self.campaign_time_now_s()
            self._write("/rig/status", msg, t)
            if msg.state in (2, 3):   # STATE_TRIPPED, STATE_FAULT
                key = (msg.state, msg.reason, msg.channel, msg.drive_id)
                if key != getattr(self, "_last_fault", None):
                    self._last_fault = key
                    self._event("interlock" if msg.state == 2 else "fault", t, source="rig/status",
                                drive_id=msg.drive_id, channel=msg.channel, reason=msg.reason)
            else:
                self._last_fault = None

    def log_playout_result(self, drive_msg, result_msg) -> None:
        """The drive as published and the rig's PlayoutResult (RosRig's ``on_result`` hook)."""
        with self._lock:
            if self._closed:
                return
            t = self._current["t0"] if self._current is not None else self._cursor_s
            self._rig_drive_id = drive_msg.id
            self._write("/rig/drive", drive_msg, t)
            self._write("/rig/playout_result", result_msg, t)
            if result_msg.result != 0:
                names = {1: "tripped", 2: "rejected", 3: "aborted"}
                self._event("interlock" if result_msg.result == 1 else "playout_failed", t,
                            source="rig/playout_result", drive_id=result_msg.drive_id,
                            result=names.get(result_msg.result, str(result_msg.result)),
                            channel=result_msg.channel, reason=result_msg.reason,
                            samples_played=int(result_msg.samples_played))
            self.flush()

    # -- end -------------------------------------------------------------------------------
    def close(self, result: Optional[CampaignResult] = None) -> dict[str, Any]:
        """Write what is pending, the summary and the footer; returns what to merge into summary.json."""
        with self._lock:
            if self._closed:
                return self.summary()
            if self._pending is not None:
                # nothing confirmed the step: the runner stopped after it (safeguard) or failed
                self._emit_playout(self._pending, "rejected")
                self._pending = None
            if self._current is not None:
                # a playout started and never came back: the rig failed or tripped on it
                cur = self._current
                self._event("playout_failed", cur["t0"], source="campaign", seq=cur["seq"], purpose=cur["purpose"],
                            iteration=cur["iteration"], drive_id=self._rig_drive_id or "",
                            reason=result.stop_reason if result is not None else "campaign ended")
                self._current = None
            fields: dict[str, Any] = {}
            if result is not None and result.estimate is not None and not self._frf_logged:
                self._write_frf(result.estimate, 0.0)   # an identification reused, not played
            if result is not None:
                fields = {"converged": bool(result.converged), "failed": bool(result.failed),
                          "stop_reason": result.stop_reason, "playouts": dict(result.playouts)}
            self._event("campaign_closed", self._cursor_s, **fields)
            self._writer.finish()
            self._fh.flush()
            if self.fsync:
                os.fsync(self._fh.fileno())
            self._fh.close()
            self._closed = True
            return self.summary()

    def summary(self) -> dict[str, Any]:
        return {"file": self.path.name, "profile": PROFILE, "t_start_ns": self.t_start_ns,
                "iteration_origin_s": self._iter_origin_s, "window_s": self._window_s,
                "messages": dict(sorted(self.counts.items()))}

    def __enter__(self) -> "McapCampaignLogger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _clean(value: Any) -> Any:
    """JSON-safe copy: numpy to Python, NaN/Inf to None, tuples to lists."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


# -- wiring for the iterate executable ------------------------------------------------------
def attach_campaign_record(node, run_dir, target, info, settings, *, out=None, progress: bool = True,
                           report: bool = True) -> tuple[list[Observer], Callable[[Optional[CampaignResult]], dict]]:
    """Create the MCAP logger (``run_dir/campaign.mcap``), the console progress and the hooks.

    ``node`` is the IlcNode, ``target`` the rig-matched core TimeHistory, ``info`` the RigInfo,
    ``settings`` the NodeSettings. Returns ``(observers, finish)``: put the observers in the
    campaign's fan-out (the progress observer first); call ``finish(result)`` once the campaign
    is over (``None`` when it raised): it closes the MCAP, writes the report and returns the
    dict to merge into summary.json. ``finish`` is idempotent and never raises for the report.
    """
    import sys
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rig_msgs.msg import ForceBlock, RigStatus
    from .progress import ConsoleProgress
    from rig_contract.qos import LATCHED

    run_dir = Path(run_dir)
    out = out if out is not None else sys.stdout
    cfg = settings.config
    logger = McapCampaignLogger(
        run_dir / MCAP_NAME, campaign_id=node.campaign_id, channel_names=list(target.channel_names),
        units=list(target.units), drive_channels=list(info.drive_channels), drive_units=list(info.drive_units),
        sample_rate=info.sample_rate, target=target.data, parameters=dict(settings.values),
        method=cfg.method, tolerance_pct=cfg.tolerance_pct)
    write_layout(run_dir / "foxglove_layout.json", list(target.channel_names), list(info.drive_channels))
    previous = node.rig.on_result

    def on_result(drive_msg, result_msg):
        if previous is not None:
            previous(drive_msg, result_msg)
        try:
            logger.log_playout_result(drive_msg, result_msg)
        except Exception as exc:  # the record must never stop the campaign
            node.get_logger().error(f"campaign record: {exc}")

    node.rig.on_result = on_result
    subs = [node.create_subscription(RigStatus, "rig/status", logger.log_rig_status, LATCHED)]
    observers: list[Observer] = []
    prog = None
    if progress:
        prog = ConsoleProgress(out=out)
        observers.append(prog)
        stream_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
        subs.append(node.create_subscription(ForceBlock, "rig/force_stream", prog.on_force_block, stream_qos))
    observers.append(logger)
    done: dict[str, Any] = {}

    def finish(result: Optional[CampaignResult]) -> dict[str, Any]:
        if done:
            return done
        node.rig.on_result = previous
        for sub in subs:
            try:
                node.destroy_subscription(sub)
            except Exception:
                pass
        if prog is not None:
            prog.close()
        done["mcap"] = logger.close(result)
        done["foxglove_layout"] = "foxglove_layout.json"
        if report and result is not None:
            try:
                from .report import write_report
                done.update(write_report(run_dir, result, target.data, info.sample_rate,
                                         list(target.channel_names), list(target.units),
                                         list(info.drive_channels), list(info.drive_units)))
            except Exception as exc:  # a figure that fails must not lose the run's summary
                done["report_error"] = f"{type(exc).__name__}: {exc}"
        return done

    return observers, finish


# -- the Foxglove layout ----------------------------------------------------------------------
_COLORS = ["#4e98e2", "#f5774d", "#61cbff", "#a395e2", "#f7df71", "#5cd6a9"]


def foxglove_layout(channel_names: Sequence[str], drive_channels: Optional[Sequence[str]] = None) -> dict[str, Any]:
    """A Foxglove layout: per channel target vs response, the error, the drive, and the convergence."""
    cfg: dict[str, Any] = {}

    def plot(pid: str, title: str, paths: list[tuple[str, str]]) -> str:
        cfg[pid] = {
            "title": title,
            "paths": [{"value": v, "label": lab, "enabled": True, "timestampMethod": "receiveTime",
                       "color": _COLORS[i % len(_COLORS)], "showLine": True} for i, (v, lab) in enumerate(paths)],
            "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
            "showPlotValuesInLegend": True, "isSynced": True, "xAxisVal": "timestamp", "sidebarDimension": 240,
        }
        return pid

    tvr = []
    for i, name in enumerate(channel_names):
        tvr.append(plot(f"Plot!tvr{i}", f"{name}: target vs response", [
            (f"/campaign/target_frames.values[{i}]", f"target {name}"),
            (f"/campaign/response_frames.values[{i}]", f"response {name}")]))
    err = plot("Plot!error", "error (target - response)",
               [(f"/campaign/error_frames.values[{i}]", f"error {n}") for i, n in enumerate(channel_names)])
    drives = list(drive_channels) if drive_channels else [f"drive {i}" for i in range(len(channel_names))]
    drv = plot("Plot!drive", "drive", [(f"/campaign/drive_frames.values[{i}]", n) for i, n in enumerate(drives)])
    conv = plot("Plot!convergence", "relative RMS error % per channel (one point per iteration)",
                [(f"/campaign/iteration_report.rms_error_pct[{i}]", f"{n} rms error %")
                 for i, n in enumerate(channel_names)])
    cfg["RawMessages!report"] = {"topicPath": "/campaign/iteration_report", "diffEnabled": False,
                                 "diffMethod": "custom", "diffTopicPath": "", "showFullMessageForDiff": False}
    cfg["RawMessages!events"] = {"topicPath": "/campaign/events", "diffEnabled": False, "diffMethod": "custom",
                                 "diffTopicPath": "", "showFullMessageForDiff": False}

    def stack(ids: list[str], direction: str) -> Any:
        if len(ids) == 1:
            return ids[0]
        first = ids[0]
        return {"first": first, "second": stack(ids[1:], direction), "direction": direction,
                "splitPercentage": 100.0 / len(ids)}

    left = stack(tvr, "column")
    right = stack([err, drv, conv, "RawMessages!report"], "column")
    layout = {"first": left, "second": {"first": right, "second": "RawMessages!events", "direction": "row",
                                        "splitPercentage": 80}, "direction": "row", "splitPercentage": 50}
    return {"configById": cfg, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1, "messageOrder": "receiveTime"}, "layout": layout}


def write_layout(path: str | os.PathLike, channel_names: Sequence[str],
                 drive_channels: Optional[Sequence[str]] = None) -> None:
    text = json.dumps(foxglove_layout(channel_names, drive_channels), indent=2) + "\n"
    Path(path).write_text(text, encoding="utf-8")
