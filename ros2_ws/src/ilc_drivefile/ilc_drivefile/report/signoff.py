"""The sign-off sheet of a run: per channel every criterion against its limit, pass or fail.

A test engineer signs a drive file off per channel: the relative RMS error (eq 39) below its
tolerance, and where the campaign set them, the peak ratio max|y|/max|r| and the rainflow
pseudo-damage ratio inside their bands; and the final drive inside the rig's drive limits.
:func:`signoff_rows` makes those rows (plain JSON values, kept in summary.json under
``report.signoff`` so ``runs show`` and ``runs compare`` print the same table), :func:`drive_rows`
the drive against its limits; :func:`signoff_markdown` and :func:`signoff_text` print them.
"""
from __future__ import annotations

import math
from typing import Any, Optional, Sequence

import numpy as np


def _num(x: Any) -> Optional[float]:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return round(v, 6) if math.isfinite(v) else None


def _in(v: Optional[float], band: Optional[Sequence[float]]) -> Optional[bool]:
    if band is None:
        return None
    return v is not None and float(band[0]) <= v <= float(band[1])


def signoff_rows(names: Sequence[str], rms_error_pct: Sequence[float], tolerances: Sequence[float],
                 peak_ratio: Sequence[float], damage_ratio: Sequence[float],
                 peak_band: Optional[Sequence[float]], damage_band: Optional[Sequence[float]]) -> list[dict[str, Any]]:
    """One row per response channel: each criterion's value, its limit, whether it holds.

    ``peak`` / ``damage`` are None where no band was set (the value is shown, not judged);
    ``passed`` is every judged criterion of the channel.
    """
    rows = []
    for c, name in enumerate(names):
        rms, tol = _num(rms_error_pct[c]), _num(tolerances[c])
        peak, damage = _num(peak_ratio[c]), _num(damage_ratio[c])
        row: dict[str, Any] = {"channel": str(name), "rms_error_pct": rms, "tolerance_pct": tol,
                               "rms": rms is not None and tol is not None and rms < tol,
                               "peak_ratio": peak, "peak_band": None if peak_band is None else [float(v) for v in peak_band],
                               "peak": _in(peak, peak_band),
                               "damage_ratio": damage,
                               "damage_band": None if damage_band is None else [float(v) for v in damage_band],
                               "damage": _in(damage, damage_band)}
        row["passed"] = bool(row["rms"] and row["peak"] is not False and row["damage"] is not False)
        rows.append(row)
    return rows


def peak_ratios(response: np.ndarray, target: np.ndarray) -> np.ndarray:
    """max |y_c| / max |r_c| per channel (NaN for an all-zero target channel)."""
    peak_r = np.max(np.abs(target), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(peak_r > 0, np.max(np.abs(response), axis=0) / np.where(peak_r > 0, peak_r, 1.0), np.nan)


def drive_rows(names: Sequence[str], units: Sequence[str], drive: np.ndarray,
               limits: Optional[np.ndarray]) -> list[dict[str, Any]]:
    """Per drive channel: the final drive's peak |u|, the rig's limit and the peak as % of it."""
    peaks = np.max(np.abs(drive), axis=0) if drive.size else np.zeros(len(names))
    lim = np.asarray(limits, dtype=np.float64) if limits is not None else np.zeros(0)
    rows = []
    for c, name in enumerate(names):
        limit = float(lim[c]) if c < lim.size and lim[c] > 0 else None
        rows.append({"channel": str(name), "unit": str(units[c]) if c < len(units) else "",
                     "peak": _num(peaks[c]), "limit": limit,
                     "pct_of_limit": None if limit is None else _num(100.0 * peaks[c] / limit),
                     "within": None if limit is None else bool(peaks[c] <= limit)})
    return rows


def _verdict(v: Optional[bool]) -> str:
    return "–" if v is None else ("pass" if v else "**FAIL**")


def _band(band: Optional[Sequence[float]]) -> str:
    return "–" if band is None else f"{band[0]:g}–{band[1]:g}"


def _f(v: Optional[float], spec: str) -> str:
    return "–" if v is None else format(v, spec)


def signoff_markdown(rows: Sequence[dict[str, Any]], drives: Sequence[dict[str, Any]], iteration: Optional[int]) -> list[str]:
    """The sign-off section of report.md."""
    if not rows:
        return []
    held = all(r["passed"] for r in rows)
    lines = [f"## Sign-off (iteration {iteration}): {'**PASS**' if held else '**FAIL**'}", "",
             "| channel | RMS error % | tolerance % | RMS | peak ratio | band | peak | damage ratio | band | damage "
             "| channel |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['channel']} | {_f(r['rms_error_pct'], '.3f')} | {_f(r['tolerance_pct'], 'g')} | "
                     f"{_verdict(r['rms'])} | {_f(r['peak_ratio'], '.3f')} | {_band(r['peak_band'])} | "
                     f"{_verdict(r['peak'])} | {_f(r['damage_ratio'], '.3f')} | {_band(r['damage_band'])} | "
                     f"{_verdict(r['damage'])} | {'pass' if r['passed'] else '**FAIL**'} |")
    lines += ["", "A band shown as – is not a criterion of this campaign (the ratio is reported, not judged).", ""]
    if drives:
        lines += ["### Final drive against the rig's limits", "", "| drive channel | peak \\|u\\| | limit | % of limit |",
                  "|---|---|---|---|"]
        for d in drives:
            unit = f" {d['unit']}" if d["unit"] else ""
            lines.append(f"| {d['channel']} | {_f(d['peak'], '.4g')}{unit} | "
                         f"{_f(d['limit'], '.4g')}{unit if d['limit'] is not None else ''} | "
                         f"{_f(d['pct_of_limit'], '.1f')} |")
        lines.append("")
    return lines


def signoff_text(rows: Sequence[dict[str, Any]], drives: Sequence[dict[str, Any]] = ()) -> list[str]:
    """The same table for a terminal (``runs show``)."""
    if not rows:
        return []
    w = max(7, max(len(r["channel"]) for r in rows))
    out = [f"  {'channel':<{w}}  {'rms %':>7} {'tol %':>6} {'':4}  {'peak':>6} {'band':>9} {'':4}  "
           f"{'damage':>7} {'band':>9} {'':4}  verdict"]
    for r in rows:
        def mark(v: Optional[bool]) -> str:
            return "  - " if v is None else (" ok " if v else "FAIL")
        out.append(f"  {r['channel']:<{w}}  {_f(r['rms_error_pct'], '7.3f')} {_f(r['tolerance_pct'], '6g')} "
                   f"{mark(r['rms'])}  {_f(r['peak_ratio'], '6.3f')} {_band(r['peak_band']):>9} {mark(r['peak'])}  "
                   f"{_f(r['damage_ratio'], '7.3f')} {_band(r['damage_band']):>9} {mark(r['damage'])}  "
                   f"{'pass' if r['passed'] else 'FAIL'}")
    for d in drives:
        out.append(f"  drive {d['channel']}: peak {_f(d['peak'], '.4g')} {d['unit']}"
                   + (f", {_f(d['pct_of_limit'], '.1f')} % of the limit {d['limit']:.4g}" if d["limit"] else
                      ", no limit published"))
    return out
