"""``runs``: list the runs of an output directory, show one, compare two, export any iteration's drive,
recover a record.

::

    runs list    [DIR] [--dir DIR]
    runs show    RUN [--dir DIR] [--json]
    runs compare RUN RUN [--dir DIR] [--json]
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

What is read about a run is in :mod:`.runs_read`, what ``list``, ``show`` and ``compare`` print
in :mod:`.runs_view`. Reads the record with :mod:`ilc_drivefile.record.reader`: no ROS environment
is needed.
Exit status: 0 done, 2 bad argument or unreadable input (one line on stderr), 4 an output
could not be written.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Optional

from .record.reader import RecordError, Status, purpose_codes, record_events
from .record.topics import MCAP_NAME
from .runs_read import WANTED, RunsError, find_drive, resolve_run
from .runs_sets import refuse_set
from .runs_view import cmd_compare, cmd_list, cmd_show
from .streams import console

EXIT_OK, EXIT_BAD, EXIT_OUTPUT = 0, 2, 4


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
    refuse_set(run, "export")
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
    p = _Parser(prog="runs", description="list, show, compare and export the runs of iterate; recover a record",
                epilog="exit status: 0 done; 2 a bad argument or unreadable input (one line on stderr); 4 an "
                       "output could not be written")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    a = sub.add_parser("list", help="list the runs of an output directory")
    a.add_argument("directory", nargs="?", help="output directory (iterate's output_dir), default runs")
    a.add_argument("--dir", default="runs", help="the same, as an option")
    a.set_defaults(func=cmd_list)
    b = sub.add_parser("show", help="header, sign-off table, iterations, playouts, errors and files of a run")
    b.add_argument("run", help="run name under --dir (latest works), run directory or campaign.mcap")
    b.add_argument("--dir", default="runs")
    b.add_argument("--json", action="store_true", help="print JSON")
    b.set_defaults(func=cmd_show)
    e = sub.add_parser("compare", help="two runs side by side: errors per iteration, playouts, final sign-off")
    e.add_argument("run_a", metavar="RUN", help="the first run (name under --dir, run directory or campaign.mcap)")
    e.add_argument("run_b", metavar="RUN", help="the second run")
    e.add_argument("--dir", default="runs")
    e.add_argument("--json", action="store_true", help="print JSON")
    e.set_defaults(func=cmd_compare)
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
