"""What ``runs list``, ``runs show`` and ``runs compare`` print (from :mod:`.runs_read`).

``list``: one line per run with its date, rig, method, status, the iteration it converged at,
the last iteration k, the final error and the playouts (identification excluded). ``show``: a
run's header, its sign-off table (:mod:`.report.signoff`, as in report.md), every iteration,
the playouts in the record, errors, files. ``compare A B``: two runs side by side: what ran,
the errors per iteration, the playouts and the final sign-off. A drive set is listed with its
targets under it and shown as its targets' table (:mod:`.runs_sets`).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional

from .report.signoff import signoff_text
from .runs_read import list_runs, resolve_run, run_overview, show_run
from .runs_sets import is_set, print_set, refuse_set, set_overview, show_set

EXIT_OK = 0


def _fmt(v: Any, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def cmd_list(args) -> int:
    root = Path(args.directory or args.dir)
    runs = list_runs(root)
    if not runs:
        print(f"{root}: no runs")
        return EXIT_OK
    rows = []
    for r in runs:
        if is_set(r):
            row = set_overview(r)
            rows += [row] + [{**t, "run": f"  {t['run']}"} for t in row["targets"]]
        else:
            rows.append(run_overview(r))
    w = max(3, max(len(r["run"]) for r in rows))
    rw = max(3, max(len(str(r["rig"])) for r in rows))
    mw = max(6, max(len(str(r["method"])) for r in rows))
    print(f"{'run':<{w}}  {'date':<16}  {'rig':<{rw}}  {'method':<{mw}}  {'status':<13}  {'conv. k':>7}  "
          f"{'last k':>6}  {'max err %':>9}  {'playouts':>8}")
    for r in rows:
        print(f"{r['run']:<{w}}  {r['date']:<16}  {r['rig']:<{rw}}  {r['method']:<{mw}}  {r['status']:<13}  "
              f"{_fmt(r['converged_at'], 'd'):>7}  {_fmt(r['last_k'], 'd'):>6}  "
              f"{_fmt(r['final_max_error_pct']):>9}  {_fmt(r['playouts'], 'd'):>8}")
    return EXIT_OK


def _what(info: dict[str, Any]) -> str:
    method = str(info.get("method"))
    if info.get("variant") and method == "qnilc":
        method += f" {info['variant']}"
    elif method == "classical" and info.get("gain") is not None:
        method += f" {float(info['gain']):g}"
    h = info.get("header") or {}
    rig = f"rig {info.get('rig')}" + (f" (kernel {h['kernel']})" if h.get("kernel") else "")
    return f"{method} on {rig}"


def print_run(info: dict[str, Any]) -> None:
    names = info.get("channel_names") or []
    h = info.get("header") or {}
    print(f"run {info['run']}  ({info.get('date')})")
    print(f"  {_what(info)}, tolerance {info.get('tolerance_pct')} %, "
          f"{'converged' if info.get('converged') else 'not converged'}"
          + (f" at k = {info['converged_at_iteration']}" if info.get("converged_at_iteration") is not None else "")
          + (", FAILED" if info.get("failed") else "") + f": {info.get('stop_reason')}")
    if h.get("target"):
        print(f"  target {h['target']}" + (f" (sha256 {h['target_sha256']})" if h.get("target_sha256") else ""))
    pl = info.get("playouts")
    if isinstance(pl, dict):
        print("  playouts: " + ", ".join(f"{k} {v}" for k, v in pl.items()))
    if info.get("signoff"):
        held = all(r.get("passed") for r in info["signoff"])
        print(f"sign-off: {'PASS' if held else 'FAIL'}")
        for line in signoff_text(info["signoff"], info.get("drive") or ()):
            print(line)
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
    run = resolve_run(args.run, args.dir)
    info = show_set(run) if is_set(run) else show_run(run)
    if args.json:
        print(json.dumps(info, indent=2))
    elif is_set(run):
        print_set(info)
    else:
        print_run(info)
    return EXIT_OK


# -- compare ----------------------------------------------------------------------------------
def _playouts(info: dict[str, Any]) -> str:
    pl = info.get("playouts")
    if not isinstance(pl, dict):
        return "-"
    return f"{pl.get('total', '-')} (+{pl.get('identification', 0)} identification)"


def _verdict(info: dict[str, Any]) -> str:
    rows = info.get("signoff")
    if not rows:
        return "-"
    failed = [r["channel"] for r in rows if not r.get("passed")]
    return "PASS" if not failed else "FAIL: " + ", ".join(failed)


def _errors(it: Optional[dict[str, Any]], per_channel: bool) -> str:
    if it is None:
        return ""
    errs = [v for v in (it.get("rms_error_pct") or [])]
    if per_channel:
        return " ".join(f"{_fmt(v, '7.2f')}" for v in errs)
    return _fmt(max((v for v in errs if v is not None), default=None), "7.2f")


def compare_lines(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """Two runs side by side: what ran, when it converged, playouts, errors per iteration, sign-off."""
    names_a, names_b = a.get("channel_names") or [], b.get("channel_names") or []
    per_channel = names_a == names_b and 0 < len(names_a) <= 4
    fields = (("date", a.get("date"), b.get("date")), ("method", _what(a), _what(b)),
              ("converged at k", a.get("converged_at_iteration"), b.get("converged_at_iteration")),
              ("stop reason", a.get("stop_reason"), b.get("stop_reason")),
              ("playouts", _playouts(a), _playouts(b)), ("sign-off", _verdict(a), _verdict(b)))
    col = max([30, (8 * len(names_a) - 1) if per_channel else 30] + [len(str(fa)) + 1 for _, fa, _ in fields])
    lines = [f"{'':16}  {'A: ' + Path(a['run']).name:<{col}}  B: {Path(b['run']).name}"]
    for label, fa, fb in fields:
        lines.append(f"{label:<16}  {str(fa if fa is not None else '-'):<{col}}  {fb if fb is not None else '-'}")
    head = " ".join(f"{n[:7]:>7}" for n in names_a) if per_channel else "max err %"
    lines += ["", f"{'k':>3}  {'rms error %':<14}  {head:<{col}}  {head if per_channel else 'max err %'}"]
    by_k = [{it.get("k"): it for it in info["iterations"]} for info in (a, b)]
    for k in sorted(set(by_k[0]) | set(by_k[1]), key=lambda v: (v is None, v)):
        lines.append(f"{k:>3}  {'':14}  {_errors(by_k[0].get(k), per_channel):<{col}}  "
                     f"{_errors(by_k[1].get(k), per_channel)}")
    for tag, info in (("A", a), ("B", b)):
        if info.get("signoff"):
            lines += ["", f"final sign-off of {tag} ({Path(info['run']).name}):"] + signoff_text(info["signoff"],
                                                                                              info.get("drive") or ())
    return lines


def cmd_compare(args) -> int:
    runs = [resolve_run(r, args.dir) for r in (args.run_a, args.run_b)]
    for r in runs:
        refuse_set(r, "compare")
    a, b = (show_run(r) for r in runs)
    if args.json:
        keys = ("run", "date", "method", "variant", "gain", "rig", "converged", "converged_at_iteration", "stop_reason",
                "playouts", "iterations", "signoff", "drive")
        print(json.dumps({"a": {k: a.get(k) for k in keys}, "b": {k: b.get(k) for k in keys}}, indent=2))
    else:
        for line in compare_lines(a, b):
            print(line.rstrip())
    return EXIT_OK
