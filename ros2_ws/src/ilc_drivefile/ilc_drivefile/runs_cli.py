"""``runs``: list the runs of an output directory, show one, export any iteration's drive, recover a record.

::

    runs list    [DIR] [--dir DIR]
    runs show    RUN [--dir DIR] [--json]
    runs export  RUN -k K [--purpose accepted|initial|iteration|estimating|rejected|identification]
                 [--response] [--section] [--time-type DRIVE|RESPONSE] [-o FILE] [--dir DIR]
    runs recover RUN [--dir DIR]

RUN is a run directory name under DIR (default ``runs``; ``latest`` works), a path to a run
directory, or a path to a ``campaign.mcap``. ``show`` and ``list`` read ``summary.json`` when the
run finished and the MCAP record otherwise (a crashed run: every completed chunk is read).
``export`` reads the drive from ``/campaign/drive`` (the record as played, lead-in/out included;
``--section`` keeps the target section only; ``--response``: the response of that playout from
``/campaign/response``) and writes it with :func:`ilc_drivefile.core.files.write_time_history`:
a drive as RPC III ``TIME_TYPE DRIVE`` (by default ``drive_kNN_played.drv`` and ``.csv`` in the
run directory, ``drive_kNN`` with ``--section``), a response as ``TIME_TYPE RESPONSE``
(``response_kNN_played.rsp``), whatever suffix ``-o`` names unless ``--time-type`` says otherwise. ``recover`` makes a
record cut short by a crash a complete MCAP again (:mod:`ilc_drivefile.record.recover`).

Reads the record with :mod:`ilc_drivefile.record.reader`: no ROS environment is needed.
Exit status: 0 done, 2 bad argument or unreadable input (one line on stderr), 4 an output
could not be written.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any, Optional

from .record.reader import RecordError, Status, iter_messages, purpose_codes, record_events, time_history
from .record.topics import MCAP_NAME
from .streams import console

EXIT_OK, EXIT_BAD, EXIT_OUTPUT = 0, 2, 4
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
        if p.is_dir() and ((p / MCAP_NAME).exists() or (p / "summary.json").exists()):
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
            if p.is_dir() and not p.is_symlink() and ((p / "summary.json").exists() or (p / MCAP_NAME).exists()):
                out.append(p)
        except OSError:
            continue
    return out


def load_summary(run: Path) -> Optional[dict[str, Any]]:
    """The run's summary.json, unless the run has gone on since it was written (a resumed campaign
    keeps its previous summary until it writes its own: its checkpoint is then newer)."""
    try:
        value = json.loads((run / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) and not summary_superseded(run) else None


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


def _fmt(v: Any, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def _record_info(run: Path) -> tuple[list[dict[str, Any]], dict[str, Any], Optional[Status]]:
    mcap = run / MCAP_NAME
    if not mcap.exists():
        return [], {}, None
    return record_events(mcap)


def run_overview(run: Path) -> dict[str, Any]:
    """What ``list`` prints for one run, from summary.json or else from the record."""
    s = load_summary(run)
    if s is not None:
        it = s.get("iterations") or []
        status = "failed" if s.get("failed") else ("converged" if s.get("converged") else "not converged")
        return {"run": run.name, "status": status, "method": s.get("method", "?"), "iterations": len(it),
                "final_max_error_pct": it[-1].get("max_rms_error_pct") if it else None,
                "playouts": (s.get("playouts") or {}).get("total"), "stop_reason": s.get("stop_reason", "")}
    why = run_state(run)
    out = {"run": run.name, "status": "running" if why.startswith("running") else "incomplete", "method": "?",
           "iterations": 0, "final_max_error_pct": None, "playouts": None, "stop_reason": why}
    try:
        events, params, st = _record_info(run)
    except RecordError as exc:
        out["stop_reason"] += f"; {exc}"
        return out
    its = [e for e in events if e.get("event") == "iteration_done"]
    out["method"] = params.get("method") or "?"
    out["iterations"] = len(its)
    if its:
        out["final_max_error_pct"] = max((v for v in its[-1].get("rms_error_pct") or [] if v is not None),
                                         default=None)
    out["playouts"] = sum(1 for e in events if e.get("event") == "playout" and e.get("purpose") != "identification")
    if st is not None and st.truncated:
        out["stop_reason"] += "; record cut short"
    return out


def cmd_list(args) -> int:
    root = Path(args.directory or args.dir)
    runs = list_runs(root)
    if not runs:
        print(f"{root}: no runs")
        return EXIT_OK
    rows = [run_overview(r) for r in runs]
    w = max(len(r["run"]) for r in rows)
    print(f"{'run':<{w}}  {'status':<13}  {'method':<9}  {'iter':>4}  {'max err %':>9}  {'playouts':>8}")
    for r in rows:
        print(f"{r['run']:<{w}}  {r['status']:<13}  {r['method']:<9}  {r['iterations']:>4}  "
              f"{_fmt(r['final_max_error_pct']):>9}  {_fmt(r['playouts'], 'd'):>8}")
    return EXIT_OK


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
                                           "channel_names", "tolerance_pct")})
    else:
        info.update({"method": params.get("method"), "channel_names": params.get("channel_names"),
                     "tolerance_pct": params.get("tolerance_pct"), "converged": None, "failed": None,
                     "stop_reason": run_state(run)})
        closed = [e for e in events if e.get("event") == "campaign_closed"]
        if closed:
            info.update({k: closed[-1].get(k) for k in ("converged", "failed", "stop_reason", "playouts")})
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


def print_run(info: dict[str, Any]) -> None:
    names = info.get("channel_names") or []
    print(f"run {info['run']}")
    print(f"  method {info.get('method')}, tolerance {info.get('tolerance_pct')} %, "
          f"{'converged' if info.get('converged') else 'not converged'}"
          + (", FAILED" if info.get("failed") else "") + f": {info.get('stop_reason')}")
    pl = info.get("playouts")
    if isinstance(pl, dict):
        print("  playouts: " + ", ".join(f"{k} {v}" for k, v in pl.items()))
    print("iterations:")
    print("    k    gain  " + "  ".join(f"{n:>10}" for n in names) + "  (relative RMS error %)")
    for it in info["iterations"]:
        errs = "  ".join(f"{_fmt(v):>10}" for v in (it.get("rms_error_pct") or []))
        print(f"  {it['k']:3d}  {_fmt(it.get('gain')):>6}  {errs}" + ("" if it.get("accepted", True) else "  rejected"))
    if info["playouts_logged"]:
        print("playouts in the record:")
        for p in info["playouts_logged"]:
            print(f"  {p['seq']:3d}  {p['purpose']:<14} k={p['iteration']:<3} {p['drive_id']}  t0 {p['t0_s']:g} s")
    print("errors:" + ("" if info["errors"] else " none"))
    for e in info["errors"]:
        print(f"  {e}")
    print("files:")
    for f in info["files"]:
        print(f"  {f['name']:<28} {f['bytes']:>12,d} bytes")


def cmd_show(args) -> int:
    info = show_run(resolve_run(args.run, args.dir))
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        print_run(info)
    return EXIT_OK


def _section(mcap: Path, msg, data, st: Status):
    events, params, _ = record_events(mcap)
    timeline = next((e for e in events if e.get("event") == "timeline"), None)
    n_target = int(params.get("target_samples", 0) or 0)
    if msg.purpose == purpose_codes(st).get("identification") or timeline is None or n_target <= 0:
        raise RunsError("--section: the record does not state the target section of this drive")
    lead = int(timeline["lead_samples"])
    return data[lead:lead + n_target]


#: RPC III TIME_TYPE and default suffix of what ``export`` writes
TIME_TYPES = {"drive": ("DRIVE", ".drv"), "response": ("RESPONSE", ".rsp")}


def export_stem(iteration: int, purpose: str, section: bool, what: str) -> str:
    """The default file name (without suffix) of an exported drive or response."""
    stem = f"{'drive' if what == 'drive' else 'response'}_k{max(iteration, 0):02d}"
    if purpose not in ("accepted", "initial", "iteration"):
        stem = f"{purpose}_{stem}" if what == "response" else f"{purpose}_k{iteration:02d}"
    return stem + ("" if section else "_played")


def cmd_export(args) -> int:
    from .core.files import write_time_history
    from .core.records import TimeHistory
    run = resolve_run(args.run, args.dir)
    mcap = run / MCAP_NAME
    if not mcap.exists():
        raise RunsError(f"{run}: no {MCAP_NAME} to export from")
    what = "response" if args.response else "drive"
    msg, count, st = find_drive(mcap, args.iteration, args.purpose, f"/campaign/{what}")
    if msg is None:
        raise RunsError(f"{run}: no {args.purpose} {what} of iteration {args.iteration} in {MCAP_NAME}"
                        + (" (the record is cut short)" if st.truncated else ""))
    data = _section(mcap, msg, msg.data, st) if args.section else msg.data
    time_type, suffix = TIME_TYPES[what]
    time_type = args.time_type or time_type
    stem = export_stem(args.iteration, args.purpose, args.section, what)
    th = TimeHistory(data=data, sample_rate=msg.sample_rate, channel_names=tuple(msg.names), units=tuple(msg.units),
                     source=f"{run.name}:{msg.id}")
    for out in ([Path(args.output)] if args.output else [run / f"{stem}{suffix}", run / f"{stem}.csv"]):
        options = {"time_type": time_type} if out.suffix.lower() != ".csv" else {}
        write_time_history(out, th, **options)
        kind = f", TIME_TYPE {time_type}" if options else ""
        print(f"runs: wrote {out} ({th.num_samples} samples x {th.num_channels}, {what} {msg.id}{kind})")
    if count > 1:
        print(f"runs: note: {count} {args.purpose} {what}s of iteration {args.iteration}; exported the last")
    return EXIT_OK


def record_to_recover(run: str, root: str) -> Path:
    """The file ``runs recover RUN`` works on: RUN itself when it names a file, else the run's record."""
    p = Path(run)
    try:
        if p.is_symlink():
            raise RunsError(f"{p}: is a symbolic link (to {os.readlink(p)}); recover the file itself")
        if p.is_file():
            return p
    except OSError as exc:
        raise RunsError(f"{run}: cannot look at it: {exc.strerror or exc}") from None
    mcap = resolve_run(run, root) / MCAP_NAME
    if mcap.is_symlink():
        raise RunsError(f"{mcap}: is a symbolic link (to {os.readlink(mcap)}); recover the file itself")
    if not mcap.exists():
        raise RunsError(f"{mcap.parent}: no {MCAP_NAME} to recover")
    return mcap


def lock_run_of(path: Path):
    """The lock of the run directory holding ``path`` (None when the directory is not a run's)."""
    from .runlock import LOCK_NAME, LockError, RunLock, RunLocked
    d = path.parent
    if not any((d / n).exists() for n in (LOCK_NAME, "checkpoint.npz", "summary.json")):
        return None
    try:
        return RunLock.acquire(d)
    except RunLocked as exc:
        raise RunsError(f"{exc}; recover it once that process has ended") from None
    except LockError as exc:
        raise RunsError(str(exc)) from None


def cmd_recover(args) -> int:
    from .record.recover import is_complete, recover
    mcap = record_to_recover(args.run, args.dir)
    lock = lock_run_of(mcap)
    try:
        if is_complete(mcap):
            print(f"runs: {mcap} is complete (it ends with its summary and footer); nothing to recover")
            return EXIT_OK
        rec = recover(mcap)
    finally:
        if lock is not None:
            lock.release()
    last = rec.last_playout
    print(f"runs: recovered {rec.path}: {rec.messages} messages in {rec.chunks} chunks, {rec.bytes_kept:,d} bytes "
          f"kept, {rec.bytes_dropped:,d} dropped ({rec.reason or 'torn tail'})")
    if last is not None:
        print(f"runs: last complete playout: {last.get('seq')} {last.get('purpose')} k={last.get('iteration')} "
              f"{last.get('drive_id')}")
    print(f"runs: the original is kept as {rec.kept}")
    return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``runs: error: ...``, exit 2)."""

    def error(self, message: str):
        print(f"runs: error: {message}", file=console(sys.stderr))
        raise SystemExit(EXIT_BAD)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="runs", description="list, show and export the runs of iterate; recover a record")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    a = sub.add_parser("list", help="list the runs of an output directory")
    a.add_argument("directory", nargs="?", help="output directory (iterate's output_dir), default runs")
    a.add_argument("--dir", default="runs", help="the same, as an option")
    a.set_defaults(func=cmd_list)
    b = sub.add_parser("show", help="iterations, playouts, errors and files of a run")
    b.add_argument("run", help="run name under --dir (latest works), run directory or campaign.mcap")
    b.add_argument("--dir", default="runs")
    b.add_argument("--json", action="store_true", help="print JSON")
    b.set_defaults(func=cmd_show)
    c = sub.add_parser("export", help="write an iteration's drive (.drv/.csv) or response (.rsp/.csv) from the "
                                      "run's MCAP")
    c.add_argument("run")
    c.add_argument("--dir", default="runs")
    c.add_argument("--iteration", "-k", type=int, required=True, help="iteration k (0 = initial drive)")
    c.add_argument("--purpose", default="accepted", choices=list(WANTED),
                   help="which playout of the iteration (default: the accepted drive)")
    c.add_argument("--section", action="store_true", help="target section only (drop lead-in/out)")
    c.add_argument("--response", action="store_true", help="the response of that playout instead of its drive")
    c.add_argument("--time-type", choices=("DRIVE", "RESPONSE"),
                   help="RPC III TIME_TYPE (default DRIVE for a drive, RESPONSE for a response, whatever the suffix)")
    c.add_argument("--output", "-o", help="file to write (.drv/.rsp/.tim/.csv); default .drv (a response: .rsp) "
                                          "and .csv into the run dir")
    c.set_defaults(func=cmd_export)
    d = sub.add_parser("recover", help="make an MCAP record cut short by a crash a complete file")
    d.add_argument("run", help="run name under --dir, run directory (its campaign.mcap) or an MCAP file")
    d.add_argument("--dir", default="runs")
    d.set_defaults(func=cmd_recover)
    return p


def main(argv: Optional[list[str]] = None) -> int:
    """The ``runs`` executable. A closed stdout (``runs show latest | head -2``) only ends the
    printing: the command finishes, exit status 0 (:mod:`.streams`)."""
    real = sys.stdout
    sys.stdout = console(real)       # print() goes through it
    try:
        return _main(argv)
    finally:
        sys.stdout = real


def _main(argv: Optional[list[str]]) -> int:
    from .core.atomic import OutputError
    from .core.records import InputError
    err = console(sys.stderr)
    try:
        args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        return args.func(args)
    except (RunsError, RecordError, InputError) as exc:
        print(f"runs: error: {exc}", file=err)
        return EXIT_BAD
    except OutputError as exc:
        print(f"runs: error: {exc}", file=err)
        return EXIT_OUTPUT
    except OSError as exc:   # anything else the file system says: one line
        print(f"runs: error: {getattr(exc, 'filename', None) or ''}: {exc.strerror or exc}", file=err)
        return EXIT_BAD


if __name__ == "__main__":
    raise SystemExit(main())
