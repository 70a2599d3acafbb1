"""What ``runs`` reads about a run: where it is, its summary or its record, what ``list`` and ``show`` print.

ROS-free: summary.json when the run finished, else the MCAP record (:mod:`.record.reader`).
"""
from __future__ import annotations

import json
import re
from datetime import datetime
from pathlib import Path
from typing import Any, Optional

from .core.driveset import SET_FILE
from .record.reader import RecordError, Status, iter_messages, purpose_codes, record_events, time_history
from .record.topics import MCAP_NAME

#: --purpose -> the TimeHistory purposes it selects ("accepted": the drive of the iteration)
WANTED = {"accepted": ("initial", "iteration"), "initial": ("initial",), "iteration": ("iteration",),
          "estimating": ("estimating",), "rejected": ("rejected",), "identification": ("identification",)}


class RunsError(Exception):
    """A one-line message for the user (exit status 2)."""


# -- reading the record ----------------------------------------------------------------------
def find_drive(path: Path, iteration: int, purpose: str = "accepted", topic: str = "/campaign/drive"):
    """The last record of an iteration and purpose on ``topic`` (``/campaign/drive``, or
    ``/campaign/response`` for the response of that playout): (decoded record or None, matches, status)."""
    if purpose not in WANTED:
        raise RunsError(f"--purpose: unknown purpose {purpose!r}")
    found, count, st, wanted = None, 0, Status(), None
    for _, _, data in iter_messages(path, {topic}, st):
        if wanted is None:     # the codes from the record's own TimeHistory definition
            codes = purpose_codes(st)
            wanted = {codes[p] for p in WANTED[purpose] if p in codes}
        head = time_history(data, samples=False)
        if head.purpose in wanted and (purpose == "identification" or head.iteration == iteration):
            found, count = data, count + 1
    return (time_history(found) if found is not None else None), count, st


# -- runs --------------------------------------------------------------------------------------
def resolve_run(run: str, root: str) -> Path:
    """The run directory that RUN names (see the module docstring)."""
    p = Path(run)
    try:
        if p.is_file() and p.suffix == ".mcap":
            return p.parent
        if p.is_dir() and ((p / MCAP_NAME).exists() or (p / "summary.json").exists() or (p / SET_FILE).exists()):
            return p
        q = Path(root) / run
        if q.is_dir():
            return q
    except OSError as exc:
        raise RunsError(f"{run}: cannot look at it: {exc.strerror or exc}") from None
    raise RunsError(f"{run}: no such run (looked for {p} and {q})")


def list_runs(root: Path) -> list[Path]:
    try:
        if not root.is_dir():
            raise RunsError(f"{root}: no such output directory")
        entries = sorted(root.iterdir())
    except OSError as exc:
        raise RunsError(f"{root}: cannot list it: {exc.strerror or exc}") from None
    out = []
    for p in entries:
        try:
            if p.is_dir() and not p.is_symlink() and ((p / "summary.json").exists() or (p / MCAP_NAME).exists()
                                                      or (p / SET_FILE).exists()):
                out.append(p)
        except OSError:
            continue
    return out


def load_summary(run: Path) -> Optional[dict[str, Any]]:
    """The run's summary.json, unless the run has gone on since it was written (a resumed campaign
    keeps its previous summary until it writes its own: its checkpoint is then newer, and its lock
    is held while it runs)."""
    from .runlock import is_locked
    try:
        value = json.loads((run / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(value, dict) or summary_superseded(run) or is_locked(run):
        return None
    return value


def summary_superseded(run: Path) -> bool:
    """Whether the run's checkpoint is newer than its summary.json (resumed since it was written)."""
    try:
        return (run / "checkpoint.npz").stat().st_mtime_ns > (run / "summary.json").stat().st_mtime_ns
    except OSError:
        return False


def run_state(run: Path) -> str:
    """Why a run has no summary (to believe): still running (its lock is held) or not."""
    from .runlock import is_locked
    if is_locked(run):
        return "running (its lock is held)"
    if (run / "summary.json").exists():
        return "resumed after its summary.json was written, no new summary (crashed, or killed)"
    return "no summary.json (crashed, or killed)"


def _record_info(run: Path) -> tuple[list[dict[str, Any]], dict[str, Any], Optional[Status]]:
    mcap = run / MCAP_NAME
    if not mcap.exists():
        return [], {}, None
    return record_events(mcap)


def run_date(run: Path, s: Optional[dict[str, Any]]) -> str:
    """When the run started: its report's date, else its directory's stamp, else its modification time."""
    header = ((s or {}).get("report") or {}).get("header") or {}
    if header.get("date"):
        return str(header["date"])[:16].replace("T", " ")
    m = re.match(r"(\d{4})(\d{2})(\d{2})-(\d{2})(\d{2})(\d{2})", run.name)
    if m:
        return f"{m[1]}-{m[2]}-{m[3]} {m[4]}:{m[5]}"
    try:
        return datetime.fromtimestamp(run.stat().st_mtime).strftime("%Y-%m-%d %H:%M")
    except OSError:
        return "?"


def method_of(values: dict[str, Any]) -> str:
    """``qnilc complex-band`` or ``classical 0.5`` from a run's parameters."""
    method = str(values.get("method") or "?")
    if method == "classical" and values.get("gain") is not None:
        return f"classical {float(values['gain']):g}"
    if method == "qnilc" and values.get("variant"):
        return f"qnilc {values['variant']}"
    return method


def run_overview(run: Path) -> dict[str, Any]:
    """What ``list`` prints for one run, from summary.json or else from the record: date, rig, method,
    status, the iteration it converged at, the last iteration k, the final error, playouts."""
    s = load_summary(run)
    if s is not None:
        it = s.get("iterations") or []
        status = "failed" if s.get("failed") else ("converged" if s.get("converged") else "not converged")
        params = {**(s.get("parameters") or {}), "method": s.get("method")}
        return {"run": run.name, "date": run_date(run, s), "rig": s.get("rig") or "?", "status": status,
                "method": method_of(params), "converged_at": s.get("converged_at_iteration"),
                "last_k": it[-1].get("k") if it else None,
                "final_max_error_pct": it[-1].get("max_rms_error_pct") if it else None,
                "playouts": (s.get("playouts") or {}).get("total"), "stop_reason": s.get("stop_reason", "")}
    why = run_state(run)
    out = {"run": run.name, "date": run_date(run, None), "rig": "?",
           "status": "running" if why.startswith("running") else "incomplete", "method": "?",
           "converged_at": None, "last_k": None, "final_max_error_pct": None, "playouts": None, "stop_reason": why}
    try:
        events, params, st = _record_info(run)
    except RecordError as exc:
        out["stop_reason"] += f"; {exc}"
        return out
    its = [e for e in events if e.get("event") == "iteration_done"]
    out["method"] = method_of({**(params.get("parameters") or {}), "method": params.get("method")})
    out["rig"] = params.get("rig_name") or "?"
    if its:
        out["last_k"] = its[-1].get("iteration")
        out["final_max_error_pct"] = max((v for v in its[-1].get("rms_error_pct") or [] if v is not None),
                                         default=None)
        done = [e.get("iteration") for e in its if e.get("converged")]
        out["converged_at"] = done[0] if done else None
    out["playouts"] = sum(1 for e in events if e.get("event") == "playout" and e.get("purpose") != "identification")
    if st is not None and st.truncated:
        out["stop_reason"] += "; record cut short"
    return out


def _iterations_from(s: Optional[dict[str, Any]], events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    if s is not None:
        return [{"k": it.get("k"), "gain": it.get("gain"), "rms_error_pct": it.get("rms_error_pct"),
                 "accepted": it.get("accepted")} for it in s.get("iterations", [])]
    return [{"k": e.get("iteration"), "gain": e.get("gain"), "rms_error_pct": e.get("rms_error_pct"),
             "accepted": e.get("accepted")} for e in events if e.get("event") == "iteration_done"]


def _errors_from(s, events: list[dict[str, Any]], st: Optional[Status], logged: list[dict[str, Any]]) -> list[str]:
    errors: list[str] = []
    if s is not None and s.get("failed"):
        errors.append(f"campaign failed: {s.get('stop_reason')}")
    for e in events:
        if e.get("event") in ("interlock", "fault", "playout_failed"):
            errors.append(f"{e['event']} ({e.get('source', '?')}): drive {e.get('drive_id', '')} "
                          f"channel {e.get('channel') or '-'}: {e.get('reason', '')}")
    if st is not None and st.truncated:
        errors.append(f"{MCAP_NAME} is cut short (no footer): read up to the last complete chunk"
                      + (f" ({st.error})" if st.error else "") + "; 'runs recover' makes it complete")
    started = [e for e in events if e.get("event") == "playout_started"]
    if s is None and started and (not logged or started[-1].get("seq") != logged[-1].get("seq")):
        last = started[-1]
        errors.append(f"playout {last.get('seq')} ({last.get('purpose')} k={last.get('iteration')}) "
                      "started but is not in the record")
    return errors


def show_run(run: Path) -> dict[str, Any]:
    """Everything ``show`` prints: iterations, playouts, errors, files."""
    s = load_summary(run)
    info: dict[str, Any] = {"run": str(run), "summary": s is not None}
    try:
        events, params, st = _record_info(run)
    except RecordError as exc:
        if s is None:
            raise RunsError(str(exc)) from None
        events, params, st = [], {}, None
        info["record_error"] = str(exc)
    if s is not None:
        info.update({k: s.get(k) for k in ("method", "rig", "converged", "failed", "stop_reason", "playouts",
                                           "channel_names", "tolerance_pct", "converged_at_iteration", "gain")})
        report = s.get("report") or {}
        info.update({"variant": (s.get("parameters") or {}).get("variant"), "header": report.get("header") or {},
                     "signoff": report.get("signoff"), "drive": report.get("drive"),
                     "signoff_criteria": (s.get("signoff") or {}).get("criteria")})
    else:
        info.update({"method": params.get("method"), "channel_names": params.get("channel_names"),
                     "tolerance_pct": params.get("tolerance_pct"), "converged": None, "failed": None,
                     "stop_reason": run_state(run)})
        closed = [e for e in events if e.get("event") == "campaign_closed"]
        if closed:
            info.update({k: closed[-1].get(k) for k in ("converged", "failed", "stop_reason", "playouts")})
    info["date"] = run_date(run, s)
    info["iterations"] = _iterations_from(s, events)
    info["playouts_logged"] = [{k: e.get(k) for k in ("seq", "purpose", "iteration", "drive_id", "t0_s")}
                               for e in events if e.get("event") == "playout"]
    info["errors"] = _errors_from(s, events, st, info["playouts_logged"])
    if "record_error" in info:
        info["errors"].append(info.pop("record_error"))
    try:
        info["files"] = [{"name": p.name, "bytes": p.stat().st_size} for p in sorted(run.iterdir())
                         if p.is_file() and not p.name.startswith(".")]
    except OSError as exc:
        raise RunsError(f"{run}: cannot list it: {exc.strerror or exc}") from None
    return info


