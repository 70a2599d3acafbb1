"""``report.md``: a sign-off sheet: the header (date, rig, target, method, version), the verdict per
channel, the errors per iteration, damage, and the figures."""
from __future__ import annotations

import json
import math
from typing import Any, Optional, Sequence

from .preparation import preparation_markdown
from .signoff import signoff_markdown

FIGURES = {
    "frf_magnitude": "FRF magnitude |G| per response/drive pair, with multiple coherence",
    "frf_phase": "FRF phase per response/drive pair",
    "convergence": "relative RMS error per channel versus iteration",
    "target_vs_response": "target and response after the last iteration",
    "error": "error (target - response) after the last iteration",
    "psd": "PSD of target and response after the last iteration",
    "damage": "rainflow pseudo-damage and peak ratios response/target per channel, with their sign-off bands",
    "drive_limits": "final drive per channel against the rig's drive limits",
}


def _options(cfg, variant: str = "") -> str:
    if cfg.method == "classical":
        return f"**classical**, gain {cfg.gain:g}"
    opts = cfg.qnilc.as_dict() if hasattr(cfg.qnilc, "as_dict") else {}
    text = json.dumps(opts, sort_keys=True, default=str)
    return f"**qnilc**{' `' + variant + '`' if variant else ''}, step {cfg.qnilc.step:g}; options `{text}`"


def header_lines(result, header: dict[str, Any]) -> list[str]:
    """The report's head: what was run where, on what, with what, when."""
    cfg = result.config
    h = header or {}
    rig = h.get("rig") or "?"
    what = ", ".join(v for v in (f"model {h['model']}" if h.get("model") else "",
                                 f"kernel {h['kernel']}" if h.get("kernel") else "") if v)
    lines = ["# Drive-file campaign report", "",
             f"- date: {h.get('date') or '?'}",
             f"- rig: **{rig}**" + (f" ({what})" if what else "")
             + (f", {h['sample_rate']:g} Hz" if isinstance(h.get("sample_rate"), (int, float)) else ""),
             f"- target: `{h.get('target') or '?'}`" + (f", sha256 `{h['target_sha256']}`" if h.get("target_sha256")
                                                         else ""),
             f"- method: {_options(cfg, str(h.get('variant') or ''))}",
             f"- tolerance: {cfg.tolerance_pct:g} % relative RMS error per channel (eq 39)"
             + (f"; per channel {list(cfg.signoff.channel_tolerance_pct)}"
                if getattr(cfg.signoff, "channel_tolerance_pct", ()) else ""),
             f"- ilc_drivefile {h.get('version') or '?'}"]
    if h.get("run"):
        lines.append(f"- run: `{h['run']}`")
    return lines + [""]


def _head(result) -> list[str]:
    from rig_contract.reports import playouts_total
    at = getattr(result, "converged_at", None)
    return ["## Result", "",
            f"- result: **{'converged' if result.converged else 'not converged'}**"
            + (f" at k = {at}" if result.converged and at is not None else "") + f" — {result.stop_reason}"
            + (" (the campaign failed)" if result.failed else ""),
            "- playouts: " + ", ".join(f"{k} {v}" for k, v in result.playouts.items())
            + f"; total {playouts_total(result.playouts)} (+{result.playouts.get('identification', 0)} identification)",
            ""]


def _iterations(result, names: Sequence[str]) -> list[str]:
    if not result.iterations:
        return []
    lines = ["## Iterations", "", "| k | gain | " + " | ".join(f"{n} %" for n in names) + " | max % |",
             "|---" * (len(names) + 3) + "|"]
    for r in result.iterations:
        gain = "–" if not math.isfinite(r.gain) else f"{r.gain:.3f}"
        lines.append(f"| {r.iteration} | {gain} | " + " | ".join(f"{v:.3f}" for v in r.rms_error_pct)
                     + f" | {r.max_rms_error_pct:.3f} |")
    return lines + [""]


def _damage(damage: dict[str, Any]) -> list[str]:
    if not damage:
        return []
    lines = [f"## Pseudo-damage (rainflow, ASTM E1049; S-N slope m = {damage['slope_m']:g})", "",
             f"Ratio of the response's to the target's Miner sum Σ n·S^m at iteration {damage['iteration']}"
             " (1 = the same damage; ranges only, means ignored).", "", "| channel | ratio |", "|---|---|"]
    for n, d in damage["channels"].items():
        lines.append(f"| {n} | {'–' if d['ratio'] is None else format(d['ratio'], '.4f')} |")
    return lines + [""]


def report_markdown(result, names: Sequence[str], figures: dict[str, str], damage: dict[str, Any],
                    notes: Sequence[str], header: Optional[dict[str, Any]] = None,
                    rows: Sequence[dict[str, Any]] = (), drives: Sequence[dict[str, Any]] = (),
                    iteration: Optional[int] = None) -> str:
    """The text of report.md."""
    h = header or {}
    lines = (header_lines(result, h) + preparation_markdown(h.get("preparation"), h.get("drive_set"))
             + _head(result) + signoff_markdown(rows, drives, iteration)
             + _iterations(result, names) + _damage(damage) + ["## Figures", ""])
    for key, title in FIGURES.items():
        if key in figures:
            lines += [f"### {title}", "", f"![{title}]({figures[key]})", ""]
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    lines += ["The complete record (every playout, the FRF, the reports) is in `campaign.mcap`; see "
              "docs/campaign_record.md for how to open it in Foxglove.", ""]
    return "\n".join(lines)
