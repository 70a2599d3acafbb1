"""The campaign report in the run directory: PNG figures, pseudo-damage ratios and report.md.

``write_report`` draws (matplotlib, Agg backend, nothing shown):

* ``frf_magnitude.png``: |G(f)| of every response/drive pair with each response's multiple
  coherence on a second axis; ``frf_phase.png``: the phase;
* ``convergence.png``: relative RMS error (eq 39) per channel against iteration, tolerance line;
* ``target_vs_response.png``: target and response of the last iteration, per channel;
* ``error.png``: target minus response of the last iteration;
* ``psd.png``: Welch PSD of target and response of the last iteration;
* ``damage.png``: rainflow pseudo-damage ratio response/target per channel (S-N slope m);

and writes ``report.md`` linking them, with the numbers. It returns a dict (under the key
``report``) for summary.json: the figure files, the final errors and the damage ratios.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from .core.campaign import CampaignResult
from .core.damage import damage_ratio, pseudo_damage

FIGURES = {
    "frf_magnitude": "FRF magnitude |G| per response/drive pair, with multiple coherence",
    "frf_phase": "FRF phase per response/drive pair",
    "convergence": "relative RMS error per channel versus iteration",
    "target_vs_response": "target and response after the last iteration",
    "error": "error (target - response) after the last iteration",
    "psd": "PSD of target and response after the last iteration",
    "damage": "rainflow pseudo-damage ratio response/target per channel",
}


def _num(x: float) -> Optional[float]:
    x = float(x)
    return round(x, 6) if math.isfinite(x) else None


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    tmp.replace(path)


def write_report(run_dir, result: CampaignResult, target: np.ndarray, sample_rate: float,
                 channel_names: Sequence[str], units: Sequence[str], drive_channels: Sequence[str],
                 drive_units: Sequence[str], slope_m: float = 5.0) -> dict[str, Any]:
    """Draw the figures and write report.md into ``run_dir``; returns ``{"report": {...}}``."""
    plt = _pyplot()
    run_dir = Path(run_dir)
    fs = float(sample_rate)
    target = np.asarray(target, dtype=np.float64)
    names = list(channel_names)
    units = list(units)
    dnames = list(drive_channels)
    dunits = list(drive_units)
    figures: dict[str, str] = {}
    notes: list[str] = []
    last = result.iterations[-1] if result.iterations else None

    # -- FRF -------------------------------------------------------------------------------
    est = result.estimate
    if est is not None:
        f = est.freqs
        band = result.config.band
        sel = (f > 0) & (f <= min(band[1], f[-1]))  # no excitation above the band: H1 is noise there
        m_count, n_count = est.frf.shape[1], est.frf.shape[2]
        for key in ("frf_magnitude", "frf_phase"):
            fig, axes = plt.subplots(m_count, n_count, figsize=(3.2 * n_count + 1, 2.4 * m_count + 0.6),
                                     squeeze=False, sharex=True)
            for m in range(m_count):
                for a in range(n_count):
                    ax = axes[m, a]
                    g = est.frf[sel, m, a]
                    if key == "frf_magnitude":
                        ax.semilogy(f[sel], np.abs(g), color="C0", lw=1)
                        ax2 = ax.twinx()
                        ax2.plot(f[sel], est.coherence[sel, m], color="C3", lw=0.8, alpha=0.7)
                        ax2.set_ylim(0, 1.05)
                        if a == n_count - 1:
                            ax2.set_ylabel("coherence", color="C3", fontsize=7)
                        ax2.tick_params(labelsize=6, colors="C3")
                        ylab = f"{_unit(units, m)}/{_unit(dunits, a)}"
                    else:
                        ax.plot(f[sel], np.degrees(np.angle(g)), color="C0", lw=0.8)
                        ax.set_ylim(-185, 185)
                        ax.set_yticks([-180, -90, 0, 90, 180])
                        ylab = "deg"
                    ax.axvspan(band[0], band[1], color="0.9", zorder=-1)
                    ax.set_title(f"{_name(names, m)} / {_name(dnames, a)}"
                                 + (f"  [{ylab}]" if key == "frf_magnitude" else ""), fontsize=8)
                    ax.tick_params(labelsize=6)
                    if a == 0 and key == "frf_phase":
                        ax.set_ylabel(ylab, fontsize=7)
                    if m == m_count - 1:
                        ax.set_xlabel("Hz", fontsize=7)
            fig.suptitle(f"H1 FRF {'magnitude with coherence' if key == 'frf_magnitude' else 'phase'} "
                         f"({est.averages} averages, {f[1] - f[0]:.3g} Hz lines)", fontsize=9)
            fig.tight_layout()
            _save(fig, run_dir / f"{key}.png")
            plt.close(fig)
            figures[key] = f"{key}.png"
    else:
        notes.append("no FRF: the identification did not complete")

    # -- convergence ----------------------------------------------------------------------
    if result.iterations:
        ks = [r.iteration for r in result.iterations]
        errs = np.array([r.rms_error_pct for r in result.iterations])
        fig, ax = plt.subplots(figsize=(6.5, 3.8))
        for c in range(errs.shape[1]):
            ax.semilogy(ks, errs[:, c], "o-", label=_name(names, c), ms=4)
        ax.axhline(result.config.tolerance_pct, color="k", ls="--", lw=0.8, label="tolerance")
        ax.set_xlabel("iteration k (0 = initial drive)")
        ax.set_ylabel("relative RMS error, %")
        ax.set_xticks(ks)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{result.config.method}: {result.stop_reason}", fontsize=9)
        fig.tight_layout()
        _save(fig, run_dir / "convergence.png")
        plt.close(fig)
        figures["convergence"] = "convergence.png"
    else:
        notes.append("no iteration completed")

    # -- last iteration: time histories, error, PSD, damage -------------------------------
    damage: dict[str, Any] = {}
    if last is not None:
        y = last.response
        n = min(y.shape[0], target.shape[0])
        r = target[:n]
        y = y[:n]
        t = np.arange(n) / fs
        nch = r.shape[1]
        fig, axes = plt.subplots(nch, 1, figsize=(8, 2.0 * nch + 0.6), squeeze=False, sharex=True)
        for c in range(nch):
            ax = axes[c, 0]
            ax.plot(t, r[:, c], color="k", lw=0.8, label="target")
            ax.plot(t, y[:, c], color="C1", lw=0.7, alpha=0.85, label="response")
            ax.set_ylabel(f"{_name(names, c)} [{_unit(units, c)}]", fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0, 0].legend(fontsize=7, loc="upper right")
        axes[-1, 0].set_xlabel("s")
        fig.suptitle(f"iteration {last.iteration}: target vs response", fontsize=9)
        fig.tight_layout()
        _save(fig, run_dir / "target_vs_response.png")
        plt.close(fig)
        figures["target_vs_response"] = "target_vs_response.png"

        e = r - y
        fig, axes = plt.subplots(nch, 1, figsize=(8, 2.0 * nch + 0.6), squeeze=False, sharex=True)
        for c in range(nch):
            ax = axes[c, 0]
            ax.plot(t, e[:, c], color="C3", lw=0.7)
            ax.set_ylabel(f"{_name(names, c)} [{_unit(units, c)}]", fontsize=8)
            ax.set_title(f"{_name(names, c)}: error RMS {np.sqrt(np.mean(e[:, c] ** 2)):.4g} "
                         f"({last.rms_error_pct[c]:.3g} % of target RMS)", fontsize=8)
            ax.tick_params(labelsize=7)
        axes[-1, 0].set_xlabel("s")
        fig.tight_layout()
        _save(fig, run_dir / "error.png")
        plt.close(fig)
        figures["error"] = "error.png"

        from scipy.signal import welch
        nper = int(min(n, max(64, 2 ** int(np.floor(np.log2(max(n // 4, 64)))))))
        fig, axes = plt.subplots(nch, 1, figsize=(7, 2.0 * nch + 0.6), squeeze=False, sharex=True)
        for c in range(nch):
            ax = axes[c, 0]
            fr, pr = welch(r[:, c], fs=fs, nperseg=nper)
            _, py = welch(y[:, c], fs=fs, nperseg=nper)
            ax.semilogy(fr[1:], pr[1:], color="k", lw=0.8, label="target")
            ax.semilogy(fr[1:], py[1:], color="C1", lw=0.8, label="response")
            ax.set_ylabel(f"{_unit(units, c)}²/Hz", fontsize=7)
            ax.set_title(_name(names, c), fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0, 0].legend(fontsize=7)
        axes[-1, 0].set_xlabel("Hz")
        fig.tight_layout()
        _save(fig, run_dir / "psd.png")
        plt.close(fig)
        figures["psd"] = "psd.png"

        ratio = damage_ratio(y, r, slope_m)
        damage = {"slope_m": float(slope_m), "iteration": int(last.iteration), "channels": {
            _name(names, c): {"target": _num(pseudo_damage(r[:, c], slope_m)),
                              "response": _num(pseudo_damage(y[:, c], slope_m)), "ratio": _num(ratio[c])}
            for c in range(nch)}}
        fig, ax = plt.subplots(figsize=(5.5, 3.2))
        ax.bar([_name(names, c) for c in range(nch)], np.nan_to_num(ratio), color="C2")
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        for c in range(nch):
            ax.annotate(f"{ratio[c]:.3f}", (c, np.nan_to_num(ratio[c])), ha="center", va="bottom", fontsize=8)
        ax.set_ylabel(f"pseudo-damage ratio (m = {slope_m:g})")
        ax.set_title(f"rainflow pseudo-damage response/target, iteration {last.iteration}", fontsize=9)
        fig.tight_layout()
        _save(fig, run_dir / "damage.png")
        plt.close(fig)
        figures["damage"] = "damage.png"

    final = None
    if last is not None:
        final = {"iteration": int(last.iteration),
                 "rms_error_pct": {_name(names, c): _num(v) for c, v in enumerate(last.rms_error_pct)},
                 "max_rms_error_pct": _num(last.max_rms_error_pct)}
    report = {"markdown": "report.md", "figures": figures, "final": final, "pseudo_damage": damage or None,
              "notes": notes}
    (run_dir / "report.md").write_text(_markdown(result, names, units, figures, final, damage, notes),
                                       encoding="utf-8")
    return {"report": report}


def _name(names: Sequence[str], i: int) -> str:
    return names[i] if i < len(names) else f"ch{i}"


def _unit(units: Sequence[str], i: int) -> str:
    return units[i] if i < len(units) and units[i] else "-"


def _markdown(result: CampaignResult, names, units, figures, final, damage, notes) -> str:
    cfg = result.config
    lines = ["# Drive-file campaign report", "",
             f"- method: **{cfg.method}**" + (f", gain {cfg.gain:g}" if cfg.method == "classical" else
                                               f", step {cfg.qnilc.step:g}"),
             f"- result: **{'converged' if result.converged else 'not converged'}** — {result.stop_reason}"
             + (" (the campaign failed)" if result.failed else ""),
             f"- tolerance: {cfg.tolerance_pct:g} % relative RMS error per channel (eq 39)",
             "- playouts: " + ", ".join(f"{k} {v}" for k, v in result.playouts.items())
             + f"; total {result.total_playouts} (+{result.playouts.get('identification', 0)} identification)",
             ""]
    if result.iterations:
        lines += ["## Iterations", "", "| k | gain | " + " | ".join(f"{n} %" for n in names) + " | max % |",
                  "|---" * (len(names) + 3) + "|"]
        for r in result.iterations:
            gain = "–" if not math.isfinite(r.gain) else f"{r.gain:.3f}"
            lines.append(f"| {r.iteration} | {gain} | " + " | ".join(f"{v:.3f}" for v in r.rms_error_pct)
                         + f" | {r.max_rms_error_pct:.3f} |")
        lines.append("")
    if damage:
        lines += [f"## Pseudo-damage (rainflow, ASTM E1049; S-N slope m = {damage['slope_m']:g})", "",
                  f"Ratio of the response's to the target's Miner sum Σ n·S^m at iteration {damage['iteration']}"
                  " (1 = the same damage; ranges only, means ignored).", "",
                  "| channel | ratio |", "|---|---|"]
        for n, d in damage["channels"].items():
            lines.append(f"| {n} | {'–' if d['ratio'] is None else format(d['ratio'], '.4f')} |")
        lines.append("")
    lines += ["## Figures", ""]
    for key, title in FIGURES.items():
        if key in figures:
            lines += [f"### {title}", "", f"![{title}]({figures[key]})", ""]
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    lines += ["The complete record (every playout, the FRF, the reports) is in `campaign.mcap`; see "
              "docs/campaign_record.md for how to open it in Foxglove.", ""]
    return "\n".join(lines)
