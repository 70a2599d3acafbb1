"""The report's figures, one function each: every function draws one PNG and returns its bytes.

matplotlib with the Agg backend (nothing shown); the caller writes the bytes atomically.
Functions take plain arrays and names, not the campaign objects, so each can be drawn alone.
They stay readable and quick at full-vehicle scale: time histories are drawn as a min/max
envelope of at most :data:`MAX_POINTS` points per curve (every peak kept), at most
:data:`MAX_CHANNELS` channels are drawn per figure (the callers choose which), and an FRF
of more than :data:`MAX_FRF_MATRIX` channels shows its diagonal only.
"""
from __future__ import annotations

import io
from typing import Sequence

import numpy as np

DPI = 90
MAX_POINTS = 4000        # per curve, as a min/max envelope
MAX_CHANNELS = 6         # per time-history figure
MAX_FRF_MATRIX = 4       # above: the diagonal |G_ii| only


def envelope(t: np.ndarray, x: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, x) thinned to at most ``max_points`` as the min and max of each bucket, in time order.

    Parameters
    ----------
    t, x : ndarray
        Times and values (1-D, same length).
    max_points : int
        Points kept.

    Returns
    -------
    (ndarray, ndarray)
        The same curve as drawn at the figure's resolution: peaks and troughs are kept.
    """
    n = x.shape[0]
    if n <= max_points:
        return t, x
    b = int(np.ceil(2 * n / max_points))
    m = n // b
    xb = x[:m * b].reshape(m, b)
    tb = t[:m * b].reshape(m, b)
    lo, hi = np.argmin(xb, axis=1), np.argmax(xb, axis=1)
    first = np.minimum(lo, hi)
    second = np.maximum(lo, hi)
    rows = np.arange(m)
    idx_t = np.stack([tb[rows, first], tb[rows, second]], axis=1).ravel()
    idx_x = np.stack([xb[rows, first], xb[rows, second]], axis=1).ravel()
    return idx_t, idx_x


def shown_channels(rms_error_pct: Sequence[float], limit: int = MAX_CHANNELS) -> list[int]:
    """The channels a time-history figure draws: all, or the ``limit`` with the largest error (in order)."""
    errs = np.nan_to_num(np.asarray(rms_error_pct, dtype=np.float64), nan=np.inf)
    if errs.size <= limit:
        return list(range(errs.size))
    return sorted(int(i) for i in np.argsort(-errs, kind="stable")[:limit])


def _grid(fig, hspace: float = 0.55, wspace: float = 0.35) -> None:
    """Fixed margins: half the drawing time of a tight or constrained layout."""
    fig.subplots_adjust(left=0.08, right=0.94, top=0.92, bottom=0.07, hspace=hspace, wspace=wspace)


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


def _frf_pairs(m_count: int, n_count: int) -> tuple[list[tuple[int, int]], int, int]:
    """The (response, drive) pairs drawn and the grid: the whole matrix, or its diagonal."""
    if max(m_count, n_count) <= MAX_FRF_MATRIX:
        return [(m, a) for m in range(m_count) for a in range(n_count)], m_count, n_count
    diag = [(i, i) for i in range(min(m_count, n_count))]
    cols = min(4, len(diag))
    return diag, -(-len(diag) // cols), cols


def frf(est, band: tuple[float, float], names, units, dnames, dunits, *, phase: bool) -> bytes:
    """|G(f)| with each response's multiple coherence (or the phase) per response/drive pair
    (the diagonal pairs only for more than :data:`MAX_FRF_MATRIX` channels)."""
    plt = pyplot()
    f = est.freqs
    sel = (f > 0) & (f <= min(band[1], f[-1]))  # no excitation above the band: H1 is noise there
    m_count, n_count = est.frf.shape[1], est.frf.shape[2]
    pairs, rows, cols = _frf_pairs(m_count, n_count)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols + 1, 2.4 * rows + 0.6), squeeze=False, sharex=True)
    for ax in axes.flat[len(pairs):]:
        ax.set_visible(False)
    for i, (m, a) in enumerate(pairs):
        ax = axes.flat[i]
        g = est.frf[sel, m, a]
        if phase:
            ax.plot(f[sel], np.degrees(np.angle(g)), color="C0", lw=0.8)
            ax.set_ylim(-185, 185)
            ax.set_yticks([-180, -90, 0, 90, 180])
            if i % cols == 0:
                ax.set_ylabel("deg", fontsize=7)
            title = f"{name(names, m)} / {name(dnames, a)}"
        else:
            ax.semilogy(f[sel], np.abs(g), color="C0", lw=1)
            ax2 = ax.twinx()
            ax2.plot(f[sel], est.coherence[sel, m], color="C3", lw=0.8, alpha=0.7)
            ax2.set_ylim(0, 1.05)
            if i % cols == cols - 1:
                ax2.set_ylabel("coherence", color="C3", fontsize=7)
            ax2.tick_params(labelsize=6, colors="C3")
            title = f"{name(names, m)} / {name(dnames, a)}  [{unit(units, m)}/{unit(dunits, a)}]"
        ax.axvspan(band[0], band[1], color="0.9", zorder=-1)
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=6)
        if i >= len(pairs) - cols:
            ax.set_xlabel("Hz", fontsize=7)
    what = "phase" if phase else "magnitude with coherence"
    which = "" if len(pairs) == m_count * n_count else ", diagonal"
    fig.suptitle(f"H1 FRF {what} ({est.averages} averages, {f[1] - f[0]:.3g} Hz lines{which})", fontsize=9)
    _grid(fig)
    return png(fig)


def convergence(ks: Sequence[int], errors: np.ndarray, names, tolerance_pct, title: str) -> bytes:
    """Relative RMS error per channel against the iteration number, with the tolerance (one line,
    or each channel's in its colour when the channels have tolerances of their own)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    tol = np.broadcast_to(np.asarray(tolerance_pct, dtype=np.float64), (errors.shape[1],))
    own = bool(np.ptp(tol) > 0)
    for c in range(errors.shape[1]):
        line, = ax.semilogy(ks, errors[:, c], "o-", label=name(names, c), ms=4)
        if own:
            ax.axhline(tol[c], color=line.get_color(), ls="--", lw=0.8)
    if not own:
        ax.axhline(tol[0], color="k", ls="--", lw=0.8, label="tolerance")
    ax.set_xlabel("iteration k (0 = initial drive)")
    ax.set_ylabel("relative RMS error, %")
    ax.set_xticks(list(ks))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8 if errors.shape[1] <= 8 else 6, ncol=1 if errors.shape[1] <= 8 else 3)
    ax.set_title(title + (" (dashed: each channel's tolerance)" if own else ""), fontsize=9)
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
        ax.plot(*envelope(t, r[:, c]), color="k", lw=0.8, label="target")
        ax.plot(*envelope(t, y[:, c]), color="C1", lw=0.7, alpha=0.85, label="response")
        ax.set_ylabel(f"{name(names, c)} [{unit(units, c)}]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("s")
    fig.suptitle(f"iteration {iteration}: target vs response", fontsize=9)
    _grid(fig, hspace=0.35)
    return png(fig)


def error(t: np.ndarray, e: np.ndarray, names, units, rms_error_pct: Sequence[float]) -> bytes:
    """Target minus response, a subplot per channel titled with its RMS."""
    fig, axes = _channels_figure(e.shape[1])
    for c in range(e.shape[1]):
        ax = axes[c, 0]
        ax.plot(*envelope(t, e[:, c]), color="C3", lw=0.7)
        ax.set_ylabel(f"{name(names, c)} [{unit(units, c)}]", fontsize=8)
        ax.set_title(f"{name(names, c)}: error RMS {np.sqrt(np.mean(e[:, c] ** 2)):.4g} "
                     f"({rms_error_pct[c]:.3g} % of target RMS)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("s")
    _grid(fig, hspace=0.6)
    return png(fig)


def welch(x: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD density of ``x``, as ``scipy.signal.welch(x, fs=fs, nperseg=nperseg)``
    computes it (periodic Hann window, half overlap, each segment's mean removed, mean of the
    periodograms; tested against it), in numpy: importing scipy.signal for it cost 1.7-1.9 s of the
    report worker's first drawing, holding the interpreter while the campaign ran."""
    x = np.asarray(x, dtype=np.float64)
    nper = int(min(nperseg, x.shape[0]))
    step = nper - nper // 2
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(nper) / nper)
    starts = np.arange(0, x.shape[0] - nper + 1, step)
    power = np.zeros(nper // 2 + 1)
    for s in starts:                                  # a segment at a time: no (segments x nper) copy
        seg = x[s:s + nper]
        power += np.abs(np.fft.rfft((seg - seg.mean()) * window)) ** 2
    power /= max(len(starts), 1) * fs * np.sum(window ** 2)
    power[1:-1 if nper % 2 == 0 else None] *= 2.0
    return np.fft.rfftfreq(nper, 1.0 / fs), power


def psd(r: np.ndarray, y: np.ndarray, fs: float, names, units) -> bytes:
    """Welch PSD of target and response per channel."""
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
    _grid(fig, hspace=0.6)
    return png(fig)


def _ratio_bars(ax, values: np.ndarray, names, band, ylabel: str, title: str, color: str) -> None:
    """Bars of a ratio per channel, 1 dashed, the sign-off band shaded; a bar outside it in red."""
    nch = len(values)
    v = np.nan_to_num(values)
    outside = [band is not None and not (band[0] <= values[c] <= band[1]) for c in range(nch)]
    ax.bar([name(names, c) for c in range(nch)], v, color=["C3" if o else color for o in outside])
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    if band is not None:
        ax.axhspan(band[0], band[1], color="C2", alpha=0.15, zorder=-1, label=f"sign-off band {band[0]:g}-{band[1]:g}")
        ax.legend(fontsize=7, loc="lower right")
    for c in range(nch):
        ax.annotate(f"{values[c]:.3f}", (c, v[c]), ha="center", va="bottom", fontsize=7)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.set_title(title, fontsize=9)
    ax.tick_params(labelsize=7, axis="x", rotation=30 if nch > 6 else 0)


def damage(ratio: np.ndarray, names, slope_m: float, iteration: int, peak_ratio=None, damage_band=None,
           peak_band=None) -> bytes:
    """Rainflow pseudo-damage ratio and peak ratio response/target per channel, each with its band."""
    plt = pyplot()
    panels = 1 if peak_ratio is None else 2
    fig, axes = plt.subplots(panels, 1, figsize=(6.0, 3.0 * panels), squeeze=False)
    _ratio_bars(axes[0, 0], np.asarray(ratio, dtype=np.float64), names, damage_band,
                f"pseudo-damage ratio (m = {slope_m:g})", f"rainflow pseudo-damage response/target, iteration "
                f"{iteration}", "C2")
    if peak_ratio is not None:
        _ratio_bars(axes[1, 0], np.asarray(peak_ratio, dtype=np.float64), names, peak_band,
                    "peak ratio max|y| / max|r|", f"peak ratio response/target, iteration {iteration}", "C0")
    fig.tight_layout()
    return png(fig)


def drive_limits(t: np.ndarray, u: np.ndarray, names, units, limits, iteration) -> bytes:
    """The final drive per channel (as played) against the rig's drive limit of that channel."""
    shown = list(range(min(u.shape[1], MAX_CHANNELS)))
    fig, axes = _channels_figure(len(shown))
    lim = np.asarray(limits, dtype=np.float64) if limits is not None else np.zeros(0)
    for i, c in enumerate(shown):
        ax = axes[i, 0]
        ax.plot(*envelope(t, u[:, c]), color="C0", lw=0.7)
        peak = float(np.max(np.abs(u[:, c]))) if u.shape[0] else 0.0
        if c < lim.size and lim[c] > 0:
            for sign in (1, -1):
                ax.axhline(sign * lim[c], color="C3", lw=0.9, ls="--")
            what = f"peak {peak:.4g} = {100 * peak / lim[c]:.1f} % of the limit {lim[c]:.4g}"
        else:
            what = f"peak {peak:.4g} (no limit published)"
        ax.set_ylabel(f"{name(names, c)} [{unit(units, c)}]", fontsize=8)
        ax.set_title(f"{name(names, c)}: {what}", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("s (as played: lead-in, target, lead-out)")
    fig.suptitle(f"final drive (iteration {iteration}) against the rig's drive limits"
                 + ("" if len(shown) == u.shape[1] else f" ({len(shown)} of {u.shape[1]} channels)"), fontsize=9)
    _grid(fig, hspace=0.6)
    return png(fig)
