"""What ``runs`` reads and prints about a drive set: a run directory with ``set.json`` and a folder
per target, each the run directory of one campaign (docs/driveset.md).

``list`` shows the set on one line (its targets converged, the worst final error, the playouts)
and each target under it; ``show`` the set's targets with their outcome, playouts, worst channel,
sign-off and rig time, and the totals. The set's ``summary.json`` is believed when it is newer
than every target's checkpoint and the set's lock is free; otherwise (a set running, or killed)
each target is read as ``runs`` reads any run (its summary, or its record).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional

from .core.driveset import SET_FILE
from .runs_read import RunsError, run_date, run_overview


def is_set(run: Path) -> bool:
    """Whether ``run`` is a drive set's run directory."""
    try:
        return (run / SET_FILE).is_file()
    except OSError:
        return False


def refuse_set(run: Path, what: str) -> None:
    """RunsError for a command that works on one campaign given a set."""
    if is_set(run):
        first = next(iter(_folders(run)), "01_<name>")
        raise RunsError(f"{run}: is a drive set; {what} works on one of its targets, e.g. {run / first}")


def _manifest(run: Path) -> dict[str, Any]:
    try:
        value = json.loads((run / SET_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise RunsError(f"{run / SET_FILE}: cannot read it: {getattr(exc, 'strerror', None) or exc}") from None
    if not isinstance(value, dict) or not isinstance(value.get("targets"), list):
        raise RunsError(f"{run / SET_FILE}: not the set.json of a drive set")
    return value


def _folders(run: Path) -> list[str]:
    try:
        return [str(t.get("folder")) for t in _manifest(run)["targets"]]
    except RunsError:
        return []


def set_summary_of(run: Path) -> Optional[dict[str, Any]]:
    """The set's summary.json, unless the set has gone on since (a target's checkpoint is newer) or runs now."""
    from .runlock import is_locked
    try:
        s = json.loads((run / "summary.json").read_text(encoding="utf-8"))
        written = (run / "summary.json").stat().st_mtime_ns
        newer = any((run / f / "checkpoint.npz").exists() and (run / f / "checkpoint.npz").stat().st_mtime_ns > written
                    for f in _folders(run))
    except (OSError, ValueError):
        return None
    if not isinstance(s, dict) or s.get("kind") != "drive_set" or newer or is_locked(run):
        return None
    return s


def _target_rows(run: Path) -> list[dict[str, Any]]:
    """Per target, what ``list`` prints of it (its folder read as a run; ``not run`` when it has none)."""
    rows = []
    for t in _manifest(run)["targets"]:
        folder = run / str(t.get("folder"))
        if folder.is_dir() and ((folder / "summary.json").exists() or (folder / "campaign.mcap").exists()):
            row = run_overview(folder)
        else:
            row = {"run": folder.name, "date": "-", "rig": "-", "method": "-", "status": "not run",
                   "converged_at": None, "last_k": None, "final_max_error_pct": None, "playouts": None}
        rows.append({**row, "name": t.get("name"), "file": t.get("file")})
    return rows


def set_overview(run: Path) -> dict[str, Any]:
    """What ``list`` prints for a set: the set's line and its targets' lines."""
    from .runs_read import method_of
    m = _manifest(run)
    targets = _target_rows(run)
    s = set_summary_of(run)
    done = sum(1 for r in targets if r["status"] == "converged")
    status = f"set {done}/{len(targets)}" + ("" if s is not None else " (incomplete)")
    errs = [r["final_max_error_pct"] for r in targets if r.get("final_max_error_pct") is not None]
    playouts = [r["playouts"] for r in targets if r.get("playouts") is not None]
    return {"run": run.name, "date": run_date(run, None), "rig": (m.get("rig") or {}).get("name") or "?",
            "method": method_of(m.get("parameters") or {}), "status": status, "converged_at": None, "last_k": None,
            "final_max_error_pct": max(errs) if errs else None, "playouts": sum(playouts) if playouts else None,
            "stop_reason": (s or {}).get("stop_reason", "incomplete"), "targets": targets}


def show_set(run: Path) -> dict[str, Any]:
    """Everything ``show`` prints of a set (its summary when believed, else read from its targets)."""
    m = _manifest(run)
    s = set_summary_of(run)
    info: dict[str, Any] = {"run": str(run), "kind": "drive_set", "summary": s is not None, "date": run_date(run, None),
                            "schedule": m.get("schedule"), "rig": (m.get("rig") or {}).get("name"),
                            "parameters": m.get("parameters") or {}}
    if s is not None:
        info.update({k: s.get(k) for k in ("converged", "failed", "stop_reason", "targets", "totals")})
    else:
        rows = _target_rows(run)
        info.update({"converged": None, "failed": None, "stop_reason": "running or incomplete (no summary.json "
                     "newer than its targets' checkpoints)",
                     "targets": [{"index": i, "name": r["name"], "folder": r["run"], "file": r["file"],
                                  "status": r["status"], "converged_at_iteration": r["converged_at"],
                                  "last_k": r["last_k"], "playouts": r["playouts"],
                                  "worst_rms_error_pct": r["final_max_error_pct"]}
                                 for i, r in enumerate(rows, 1)], "totals": None})
    try:
        info["files"] = [{"name": p.name + ("/" if p.is_dir() else ""), "bytes": p.stat().st_size if p.is_file() else None}
                         for p in sorted(run.iterdir()) if not p.name.startswith(".")]
    except OSError as exc:
        raise RunsError(f"{run}: cannot list it: {exc.strerror or exc}") from None
    return info


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def print_set(info: dict[str, Any]) -> None:
    """``runs show`` of a set."""
    from .runs_read import method_of
    print(f"drive set {info['run']}  ({info.get('date')})")
    print(f"  {method_of(info.get('parameters') or {})} on rig {info.get('rig')}, schedule {info.get('schedule')}")
    print(f"  {info.get('stop_reason')}" + (", FAILED" if info.get("failed") else ""))
    print("targets:")
    print(f"  {'#':>2}  {'name':<16} {'status':<13} {'conv. k':>7} {'playouts':>8} {'worst channel':<14} "
          f"{'max err %':>9}  {'sign-off':<8} {'rig time s':>10}")
    for t in info.get("targets") or []:
        held = t.get("signoff_held")
        print(f"  {t.get('index', 0):>2}  {str(t.get('name')):<16} {str(t.get('status')):<13} "
              f"{_fmt(t.get('converged_at_iteration'), 'd'):>7} {_fmt(t.get('playouts'), 'd'):>8} "
              f"{str(t.get('worst_channel') or '-'):<14} {_fmt(t.get('worst_rms_error_pct'), '.3f'):>9}  "
              f"{'-' if held is None else ('PASS' if held else 'FAIL'):<8} {_fmt(t.get('rig_time_s'), '.1f'):>10}")
    tot = info.get("totals")
    if tot:
        print(f"totals: {tot['converged']} of {tot['targets']} converged, {tot['playouts']} playouts "
              f"(+{tot['identification']} identification), rig time {tot['rig_time_s']:.1f} s")
    print("files:")
    for f in info.get("files") or []:
        size = "" if f["bytes"] is None else f"{f['bytes']:>12,d} bytes"
        print(f"  {f['name']:<28} {size}")
    print(f"(each target: runs show {Path(info['run']) / '<folder>'})")
