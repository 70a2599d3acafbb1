"""The campaign report in the run directory: PNG figures, pseudo-damage ratios and report.md.

:func:`write_report` draws (:mod:`.figures`, one function per figure):

* ``frf_magnitude.png``: |G(f)| of every response/drive pair with each response's multiple
  coherence on a second axis; ``frf_phase.png``: the phase;
* ``convergence.png``: relative RMS error (eq 39) per channel against iteration, tolerance line;
* ``target_vs_response.png``, ``error.png``, ``psd.png``: target and response of the last
  accepted iteration, their difference, their Welch PSDs;
* ``damage.png``: rainflow pseudo-damage ratio (S-N slope m) and peak ratio response/target per
  channel, each with its sign-off band where the campaign set one;
* ``drive_limits.png``: the final drive per channel against the rig's drive limits;

and writes ``report.md`` (:mod:`.markdown`) linking them, with the numbers: a header (date, rig
and kernel, target file and sha256, method and options, project version) and the sign-off
table (:mod:`.signoff`). Every file is written atomically. It returns ``{"report": {...}}`` for
summary.json: the figure files, the final errors, the damage ratios, the header and the
sign-off rows.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from ..core.atomic import atomic_write_bytes, atomic_write_text
from ..core.damage import pseudo_damage
from . import figures as fig
from .markdown import FIGURES, report_markdown
from .signoff import drive_rows, peak_ratios, signoff_rows

__all__ = ["FIGURES", "write_report"]


def _num(x: float) -> Optional[float]:
    x = float(x)
    return round(x, 6) if math.isfinite(x) else None


def final_response(result) -> tuple[Optional[int], Optional[np.ndarray], Optional[Sequence[float]]]:
    """(iteration, response over the target section, its rms_error_pct) of the last accepted iteration."""
    accepted = [r for r in result.iterations if getattr(r, "accepted", True)]
    if not accepted:
        return None, None, None
    last = accepted[-1]
    y = getattr(result, "final_response", None)
    if y is None:
        y = last.response
    return int(last.iteration), (None if y is None else np.asarray(y, dtype=np.float64)), last.rms_error_pct


def _damage(r: np.ndarray, y: np.ndarray, names, slope_m: float, k: int) -> tuple[dict[str, Any], np.ndarray]:
    """Pseudo-damage of target and response per channel (each counted once) and their ratio."""
    dt = np.array([pseudo_damage(r[:, c], slope_m) for c in range(r.shape[1])])
    dy = np.array([pseudo_damage(y[:, c], slope_m) for c in range(y.shape[1])])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dt > 0, dy / np.where(dt > 0, dt, 1.0), np.nan)
    return {"slope_m": float(slope_m), "iteration": k, "channels": {
        fig.name(names, c): {"target": _num(dt[c]), "response": _num(dy[c]), "ratio": _num(ratio[c])}
        for c in range(r.shape[1])}}, ratio


def _tolerances(result, channels: int) -> np.ndarray:
    cfg = result.config
    try:
        return np.asarray(cfg.signoff.tolerances(cfg.tolerance_pct, channels), dtype=np.float64)
    except (AttributeError, ValueError):
        return np.full(channels, float(cfg.tolerance_pct))


def _bands(result) -> tuple[Optional[tuple[float, float]], Optional[tuple[float, float]]]:
    so = getattr(result.config, "signoff", None)
    return getattr(so, "peak_ratio_band", None), getattr(so, "damage_ratio_band", None)


def write_report(run_dir, result, target: np.ndarray, sample_rate: float, channel_names: Sequence[str],
                 units: Sequence[str], drive_channels: Sequence[str], drive_units: Sequence[str],
                 slope_m: float = 5.0, keep: Sequence[str] = (), header: Optional[dict[str, Any]] = None,
                 drive_limits: Optional[np.ndarray] = None) -> dict[str, Any]:
    """Draw the figures and write report.md into ``run_dir``; returns ``{"report": {...}}``.

    ``keep``: figure keys (e.g. the FRF's, which do not change during a campaign) whose PNG
    already in ``run_dir`` is kept instead of drawn again. ``header``: what the report's head
    names (date, rig, kernel, target, target_sha256, version; :func:`.markdown.header_lines`).
    ``drive_limits``: the rig's drive limit per drive channel, for the final drive's figure and
    table.
    """
    run_dir = Path(run_dir)
    fs, names, units = float(sample_rate), list(channel_names), list(units)
    target = np.asarray(target, dtype=np.float64)
    figures: dict[str, str] = {}
    notes: list[str] = []

    def save(key: str, data: bytes) -> None:
        atomic_write_bytes(run_dir / f"{key}.png", data)
        figures[key] = f"{key}.png"

    est, band = result.estimate, tuple(result.config.band)
    if est is not None:
        for key, phase in (("frf_magnitude", False), ("frf_phase", True)):
            if key in keep and (run_dir / f"{key}.png").is_file():
                figures[key] = f"{key}.png"
                continue
            save(key, fig.frf(est, band, names, units, list(drive_channels), list(drive_units), phase=phase))
    else:
        notes.append("no FRF: the identification did not complete")
    nch = target.shape[1] if target.ndim == 2 else len(names)
    tolerances = _tolerances(result, nch)
    if result.iterations:
        ks = [r.iteration for r in result.iterations]
        errors = np.array([r.rms_error_pct for r in result.iterations])
        save("convergence", fig.convergence(ks, errors, names, tolerances,
                                            f"{result.config.method}: {result.stop_reason}"))
    else:
        notes.append("no iteration completed")
    damage: dict[str, Any] = {}
    rows: list[dict[str, Any]] = []
    drives: list[dict[str, Any]] = []
    k, y, errs = final_response(result)
    if y is not None:
        n = min(y.shape[0], target.shape[0])
        r, y = target[:n], y[:n]
        t = np.arange(n) / fs
        shown = fig.shown_channels(errs)
        if len(shown) < r.shape[1]:
            notes.append(f"the time histories and PSDs show the {len(shown)} of {r.shape[1]} channels with "
                         "the largest error")
        rs, ys = r[:, shown], y[:, shown]
        ns, us, es = [fig.name(names, c) for c in shown], [fig.unit(units, c) for c in shown], [errs[c] for c in shown]
        save("target_vs_response", fig.target_vs_response(t, rs, ys, ns, us, k))
        save("error", fig.error(t, rs - ys, ns, us, es))
        save("psd", fig.psd(rs, ys, fs, ns, us))
        damage, ratio = _damage(r, y, names, slope_m, k)
        peaks = peak_ratios(y, r)
        peak_band, damage_band = _bands(result)
        save("damage", fig.damage(ratio, names, slope_m, k, peaks, damage_band, peak_band))
        rows = signoff_rows(names, errs, tolerances, peaks, ratio, peak_band, damage_band)
    u = getattr(result, "final_drive", None)
    if u is not None and np.size(u):
        u = np.asarray(u, dtype=np.float64)
        drives = drive_rows(list(drive_channels), list(drive_units), u, drive_limits)
        save("drive_limits", fig.drive_limits(np.arange(u.shape[0]) / fs, u, list(drive_channels),
                                              list(drive_units), drive_limits, k))
    final = None
    if errs is not None:
        final = {"iteration": k, "rms_error_pct": {fig.name(names, c): _num(v) for c, v in enumerate(errs)},
                 "max_rms_error_pct": _num(np.max(errs))}
    atomic_write_text(run_dir / "report.md", report_markdown(result, names, figures, damage, notes, header or {},
                                                             rows, drives, k))
    return {"report": {"markdown": "report.md", "figures": figures, "final": final,
                       "pseudo_damage": damage or None, "notes": notes, "header": header or {},
                       "signoff": rows or None, "drive": drives or None}}
