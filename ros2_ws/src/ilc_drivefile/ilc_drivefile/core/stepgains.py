"""Step gains from one played pair and the step they scale (paper eqs 20-21 and 26, generalised).

A QNILC step's gain is measured on the response change dy a played step caused and the error
e it was made from: the paper's one real gain (eq 26, :func:`~.ilc.optimal_gain`), or a
complex gain per frequency band (eq 20 with alpha in C) from the two records' spectra on the
bands' lines (:func:`band_gains`). :func:`band_sums` gives the same inner products per band
and channel, :func:`trusted_gains` the first step's shrink towards the model,
:func:`clip_gains` the bounds, :func:`apply_gains` the step and :func:`band_lines` the FFT
lines of each band. Records are samples x channels, spectra ``rfft`` lines x channels; the
functions are pure.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .spectra import filter_by_lines


@dataclass(frozen=True)
class BandGainMeasurement:
    """The complex gains per band of one pair and how much of each band's error they explain.

    ``gains``: alpha_b (bands,), complex, unclipped; ``coherence``: rho_b in [0, 1], the squared
    coherence of the response change with the error in band b (0 for a band without energy).
    """

    gains: np.ndarray
    coherence: np.ndarray


def line_sums(error_lines: np.ndarray, change_lines: np.ndarray,
              weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per FFT line: sum_c w_c^2 conj(DY_c) E_c, sum_c w_c^2 |DY_c|^2 and sum_c w_c^2 |E_c|^2.

    Parameters
    ----------
    error_lines, change_lines : ndarray
        The spectra (lines x channels) of e and dy on the same lines.
    weights : ndarray
        The channels' weights w_c (1 / target RMS).

    Returns
    -------
    num, den, energy : ndarray
        Per line; ``num`` complex. Summed a channel at a time, in channel order.
    """
    w2 = np.asarray(weights, dtype=np.float64) ** 2
    lines = change_lines.shape[0]
    num = np.zeros(lines, dtype=np.complex128)
    den = np.zeros(lines)
    eng = np.zeros(lines)
    for c in range(change_lines.shape[1]):
        g = slice(c, c + 1)
        ee, d = error_lines[:lines, g], change_lines[:, g]
        num += (d.conj() * ee) @ w2[g]
        den += (d.real ** 2 + d.imag ** 2) @ w2[g]
        eng += (ee.real ** 2 + ee.imag ** 2) @ w2[g]
    return num, den, eng


def band_gains(error_lines: np.ndarray, change_lines: np.ndarray, change_power: float, weights: np.ndarray,
               band_index: np.ndarray, played: np.ndarray) -> BandGainMeasurement:
    """Complex gains per band from one pair: the complex line search of eqs 20-21 on the bands' lines.

    ``played`` x d caused the response change dy; the gain of band b minimising
    ||E - (alpha_b / played) DY||^2 over the band's lines is alpha_b = played <DY, E>_b / <DY, DY>_b
    (complex inner products, channels weighted by w_c^2): exact for a linear rig whose model is
    wrong by a gain and a phase per band. A band whose response change carries less than 1e-6
    of dy's energy on every line of the record gets the gain pooled over every band's lines.

    Parameters
    ----------
    error_lines, change_lines : ndarray
        E and DY on (at least) the bands' lines, lines x channels.
    change_power : float
        sum_c w_c^2 sum over every line of the record of |DY_c|^2 (the energy reference;
        :func:`~.spectra.line_power` weighted).
    weights : ndarray
        w_c per channel.
    band_index : ndarray
        The band of each line (-1: none), :func:`band_lines`.
    played : ndarray
        The gain (or gains per band) the step played.

    Returns
    -------
    BandGainMeasurement
    """
    used = np.flatnonzero(band_index >= 0)
    lines = int(used[-1]) + 1 if used.size else 0
    bi = band_index[:lines]
    sel = bi >= 0
    nb = int(band_index.max()) + 1
    num_l, den_l, eng_l = line_sums(error_lines, change_lines[:lines], weights)
    glob_den = float(den_l[sel].sum())
    glob = complex(num_l[sel].sum()) / glob_den if glob_den > 0 else 0.0
    den = np.bincount(bi[sel], weights=den_l[sel], minlength=nb)
    eng = np.bincount(bi[sel], weights=eng_l[sel], minlength=nb)
    num = (np.bincount(bi[sel], weights=num_l[sel].real, minlength=nb)
           + 1j * np.bincount(bi[sel], weights=num_l[sel].imag, minlength=nb))
    p = np.broadcast_to(np.asarray(played).reshape(-1), (den.size,))
    ok = den > 1e-6 * change_power
    gains = p * np.where(ok, num / np.where(ok, den, 1.0), glob)
    prod = den * eng
    coherence = np.where(ok & (prod > 0), np.abs(num) ** 2 / np.where(prod > 0, prod, 1.0), 0.0)
    return BandGainMeasurement(np.nan_to_num(gains, nan=0.0), np.clip(coherence, 0.0, 1.0))


def band_sums(error_lines: np.ndarray, change_lines: np.ndarray,
              band_index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per band and channel: Re <E, DY>, <DY, DY> and <E, E> over the band's FFT lines.

    Parameters
    ----------
    error_lines, change_lines : ndarray
        The spectra (``rfft`` lines x channels, at least the bands' lines) of e and dy.
    band_index : ndarray
        The band of each line (-1: none), as the band gains use.

    Returns
    -------
    cross, change, error_power : ndarray
        Each bands x channels.
    """
    lines = min(error_lines.shape[0], change_lines.shape[0], np.asarray(band_index).shape[0])
    bands = np.asarray(band_index)[:lines]
    nb = int(bands.max(initial=-1)) + 1
    used = bands >= 0
    idx = bands[used]
    e, d = error_lines[:lines][used], change_lines[:lines][used]
    out = [np.zeros((nb, e.shape[1])) for _ in range(3)]
    for c in range(e.shape[1]):                      # bincount per channel: the bands' lines summed
        ec, dc = e[:, c], d[:, c]
        out[0][:, c] = np.bincount(idx, weights=dc.real * ec.real + dc.imag * ec.imag, minlength=nb)
        out[1][:, c] = np.bincount(idx, weights=dc.real ** 2 + dc.imag ** 2, minlength=nb)
        out[2][:, c] = np.bincount(idx, weights=ec.real ** 2 + ec.imag ** 2, minlength=nb)
    return out[0], out[1], out[2]


def clip_gains(gains: np.ndarray, max_gain: float) -> np.ndarray:
    """Gains clipped to [0, max_gain]; a complex gain to |alpha| <= max_gain and Re alpha >= 0
    (a gain that would turn the step backwards is no descent)."""
    if not np.iscomplexobj(gains):
        return np.clip(gains, 0.0, max_gain)
    mag = np.abs(gains)
    g = np.where(mag > max_gain, gains * max_gain / np.maximum(mag, 1e-300), gains)
    return np.where(g.real > 0, g, 0.0)


def positive(gains: np.ndarray) -> np.ndarray:
    """Where a (real or complex) gain steps forwards."""
    return np.real(gains) > 0


def trusted_gains(gains: np.ndarray, trust: float, max_ratio: float = np.inf) -> np.ndarray:
    """Gains shrunk towards the model's gain 1 in log space: alpha^t (|alpha|^t at t arg alpha).

    Used for the first step's gain from the initial playout: a pair measured below the target
    level, as the identification is. ``trust`` 1 returns the gains, 0 ones, 0.5 the geometric
    mean of the two. Only gains that step forwards (positive, or a positive real part) are
    shrunk; the others are returned as they are, so a measured "no descent" is never turned
    into a step. ``max_ratio`` bounds |shrunk| / |alpha|: the response the pair predicts for
    the shrunk gain is at most that many times the target (a rig that answers the 10 %
    playout far more than the model says is not driven far above its target on the first step).
    """
    t = float(trust)
    gains = np.asarray(gains)
    if t == 1.0:
        return gains
    forwards = np.real(gains) > 0
    mag = np.where(forwards, np.abs(gains), 1.0)
    shrunk_mag = np.minimum(np.power(mag, t), float(max_ratio) * mag)
    if np.iscomplexobj(gains):
        shrunk = shrunk_mag * np.exp(1j * t * np.angle(np.where(forwards, gains, 1.0)))
    else:
        shrunk = shrunk_mag
    return np.where(forwards, shrunk, gains)


def apply_gains(direction: np.ndarray, gains: np.ndarray, band_index: np.ndarray | None = None) -> np.ndarray:
    """The drive step alpha d (eq 14): one real gain, or (``band_index`` given) a complex gain
    per band multiplying the step's positive FFT lines (a gain and a phase per band)."""
    if band_index is None:
        return float(np.real(gains[0])) * direction
    scale = np.where(band_index >= 0, gains[np.clip(band_index, 0, None)], 0.0)
    return filter_by_lines(direction, scale)


def log_band_edges(band: tuple[float, float], per_decade: float) -> list[float]:
    """Gain band edges for a control band (f_lo, f_hi): log-spaced from f_lo to f_hi, ``per_decade``
    bands a decade (rounded, at least one), the first band from 0 (below f_lo Z is held
    quasi-static, eq 2's band). A band starting at 0 is spanned from f_hi / 1000."""
    lo, hi = float(band[0]), float(band[1])
    lo = lo if lo > 0 else hi / 1000.0
    count = max(1, int(round(per_decade * np.log10(hi / lo))))
    inner = [lo * (hi / lo) ** (i / count) for i in range(1, count)]
    return [0.0] + inner + [hi]


def band_lines(num_samples: int, sample_rate: float, edges: list[float]) -> np.ndarray:
    """Band index of every FFT line of a record for band ``edges`` (Hz, ascending); -1 above the last."""
    f = np.fft.rfftfreq(num_samples, 1.0 / sample_rate)
    idx = np.searchsorted(np.asarray(edges[1:-1]), f, side="right")
    idx[f > edges[-1]] = -1
    return idx
