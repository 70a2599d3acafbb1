"""The report's figures, one function each: every function draws one PNG and returns its bytes.

matplotlib with the Agg backend (nothing shown); the caller writes the bytes atomically.
Functions take plain arrays and names, not the campaign objects, so each can be drawn alone.
"""
from __future__ import annotations

import io
from typing import Sequence

import numpy as np

DPI = 90


def pyplot():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def png(fig) -> bytes:
    """The figure as PNG bytes; the figure is closed."""
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=DPI)
    finally:
        pyplot().close(fig)
    return buf.getvalue()


def name(names: Sequence[str], i: int) -> str:
    return names[i] if i < len(names) else f"ch{i}"


def unit(units: Sequence[str], i: int) -> str:
    return units[i] if i < len(units) and units[i] else "-"


def frf(est, band: tuple[float, float], names, units, dnames, dunits, *, phase: bool) -> bytes:
    """|G(f)| with each response's multiple coherence (or the phase) per response/drive pair."""
    plt = pyplot()
    f = est.freqs
    sel = (f > 0) & (f <= min(band[1], f[-1]))  # no excitation above the band: H1 is noise there
    m_count, n_count = est.frf.shape[1], est.frf.shape[2]
    fig, axes = plt.subplots(m_count, n_count, figsize=(3.2 * n_count + 1, 2.4 * m_count + 0.6),
                             squeeze=False, sharex=True)
    for m in range(m_count):
        for a in range(n_count):
            ax = axes[m, a]
            g = est.frf[sel, m, a]
            if phase:
                ax.plot(f[sel], np.degrees(np.angle(g)), color="C0", lw=0.8)
                ax.set_ylim(-185, 185)
                ax.set_yticks([-180, -90, 0, 90, 180])
                if a == 0:
                    ax.set_ylabel("deg", fontsize=7)
                title = f"{name(names, m)} / {name(dnames, a)}"
            else:
                ax.semilogy(f[sel], np.abs(g), color="C0", lw=1)
                ax2 = ax.twinx()
                ax2.plot(f[sel], est.coherence[sel, m], color="C3", lw=0.8, alpha=0.7)
                ax2.set_ylim(0, 1.05)
                if a == n_count - 1:
                    ax2.set_ylabel("coherence", color="C3", fontsize=7)
                ax2.tick_params(labelsize=6, colors="C3")
                title = f"{name(names, m)} / {name(dnames, a)}  [{unit(units, m)}/{unit(dunits, a)}]"
            ax.axvspan(band[0], band[1], color="0.9", zorder=-1)
            ax.set_title(title, fontsize=8)
            ax.tick_params(labelsize=6)
            if m == m_count - 1:
                ax.set_xlabel("Hz", fontsize=7)
    what = "phase" if phase else "magnitude with coherence"
    fig.suptitle(f"H1 FRF {what} ({est.averages} averages, {f[1] - f[0]:.3g} Hz lines)", fontsize=9)
    fig.tight_layout()
    return png(fig)


def convergence(ks: Sequence[int], errors: np.ndarray, names, tolerance_pct: float, title: str) -> bytes:
    """Relative RMS error per channel against the iteration number, with the tolerance."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for c in range(errors.shape[1]):
        ax.semilogy(ks, errors[:, c], "o-", label=name(names, c), ms=4)
    ax.axhline(tolerance_pct, color="k", ls="--", lw=0.8, label="tolerance")
    ax.set_xlabel("iteration k (0 = initial drive)")
    ax.set_ylabel("relative RMS error, %")
    ax.set_xticks(list(ks))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return png(fig)


def _channels_figure(nch: int, width: float = 8):
    plt = pyplot()
    return plt.subplots(nch, 1, figsize=(width, 2.0 * nch + 0.6), squeeze=False, sharex=True)


def target_vs_response(t: np.ndarray, r: np.ndarray, y: np.ndarray, names, units, iteration: int) -> bytes:
    """Target and response of one iteration, a subplot per channel."""
    fig, axes = _channels_figure(r.shape[1])
    for c in range(r.shape[1]):
        ax = axes[c, 0]
        ax.plot(t, r[:, c], color="k", lw=0.8, label="target")
        ax.plot(t, y[:, c], color="C1", lw=0.7, alpha=0.85, label="response")
        ax.set_ylabel(f"{name(names, c)} [{unit(units, c)}]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("s")
    fig.suptitle(f"iteration {iteration}: target vs response", fontsize=9)
    fig.tight_layout()
    return png(fig)


def error(t: np.ndarray, e: np.ndarray, names, units, rms_error_pct: Sequence[float]) -> bytes:
    """Target minus response, a subplot per channel titled with its RMS."""
    fig, axes = _channels_figure(e.shape[1])
    for c in range(e.shape[1]):
        ax = axes[c, 0]
        ax.plot(t, e[:, c], color="C3", lw=0.7)
        ax.set_ylabel(f"{name(names, c)} [{unit(units, c)}]", fontsize=8)
        ax.set_title(f"{name(names, c)}: error RMS {np.sqrt(np.mean(e[:, c] ** 2)):.4g} "
                     f"({rms_error_pct[c]:.3g} % of target RMS)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("s")
    fig.tight_layout()
    return png(fig)


def psd(r: np.ndarray, y: np.ndarray, fs: float, names, units) -> bytes:
    """Welch PSD of target and response per channel."""
    from scipy.signal import welch
    n = r.shape[0]
    nper = int(min(n, max(64, 2 ** int(np.floor(np.log2(max(n // 4, 64)))))))
    fig, axes = _channels_figure(r.shape[1], width=7)
    for c in range(r.shape[1]):
        ax = axes[c, 0]
        fr, pr = welch(r[:, c], fs=fs, nperseg=nper)
        _, py = welch(y[:, c], fs=fs, nperseg=nper)
        ax.semilogy(fr[1:], pr[1:], color="k", lw=0.8, label="target")
        ax.semilogy(fr[1:], py[1:], color="C1", lw=0.8, label="response")
        ax.set_ylabel(f"{unit(units, c)}²/Hz", fontsize=7)
        ax.set_title(name(names, c), fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("Hz")
    fig.tight_layout()
    return png(fig)


def damage(ratio: np.ndarray, names, slope_m: float, iteration: int) -> bytes:
    """Rainflow pseudo-damage ratio response/target per channel."""
    plt = pyplot()
    nch = len(ratio)
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    ax.bar([name(names, c) for c in range(nch)], np.nan_to_num(ratio), color="C2")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    for c in range(nch):
        ax.annotate(f"{ratio[c]:.3f}", (c, np.nan_to_num(ratio[c])), ha="center", va="bottom", fontsize=8)
    ax.set_ylabel(f"pseudo-damage ratio (m = {slope_m:g})")
    ax.set_title(f"rainflow pseudo-damage response/target, iteration {iteration}", fontsize=9)
    fig.tight_layout()
    return png(fig)
