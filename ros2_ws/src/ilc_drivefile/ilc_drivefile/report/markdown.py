"""``report.md``: the run's method, result, playouts, errors per iteration, damage and figures."""
from __future__ import annotations

import math
from typing import Any, Sequence

FIGURES = {
    "frf_magnitude": "FRF magnitude |G| per response/drive pair, with multiple coherence",
    "frf_phase": "FRF phase per response/drive pair",
    "convergence": "relative RMS error per channel versus iteration",
    "target_vs_response": "target and response after the last iteration",
    "error": "error (target - response) after the last iteration",
    "psd": "PSD of target and response after the last iteration",
    "damage": "rainflow pseudo-damage ratio response/target per channel",
}


def _head(result) -> list[str]:
    from rig_contract.reports import playouts_total
    cfg = result.config
    extra = f", gain {cfg.gain:g}" if cfg.method == "classical" else f", step {cfg.qnilc.step:g}"
    return ["# Drive-file campaign report", "",
            f"- method: **{cfg.method}**{extra}",
            f"- result: **{'converged' if result.converged else 'not converged'}** — {result.stop_reason}"
            + (" (the campaign failed)" if result.failed else ""),
            f"- tolerance: {cfg.tolerance_pct:g} % relative RMS error per channel (eq 39)",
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
                    notes: Sequence[str]) -> str:
    """The text of report.md."""
    lines = _head(result) + _iterations(result, names) + _damage(damage) + ["## Figures", ""]
    for key, title in FIGURES.items():
        if key in figures:
            lines += [f"### {title}", "", f"![{title}]({figures[key]})", ""]
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    lines += ["The complete record (every playout, the FRF, the reports) is in `campaign.mcap`; see "
              "docs/campaign_record.md for how to open it in Foxglove.", ""]
    return "\n".join(lines)
