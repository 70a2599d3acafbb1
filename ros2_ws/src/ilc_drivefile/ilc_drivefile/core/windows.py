"""Time windows along a record: per-window inner products, and per-window scales applied to a record.

The QNILC error shapers (contact windows, window gains) measure a played pair window by
window and scale the next error by a factor per window and channel, linear between window
centres. Axis convention: records are samples x channels; window values are windows x channels.
"""
from __future__ import annotations

import numpy as np

__all__ = ["window_length", "window_sums", "scale_samples", "scale_in_place"]


def window_length(periods: float, band_high: float, sample_rate: float) -> int:
    """Samples per window of ``periods`` periods of the control band's upper edge ``band_high`` (Hz), at least 4."""
    return max(4, int(round(float(periods) * float(sample_rate) / float(band_high))))


def window_sums(a: np.ndarray, b: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per window and channel: <a, b>, <b, b> and <a, a> over whole windows.

    Parameters
    ----------
    a, b : ndarray
        Two records of the same shape, samples x channels.
    window : int
        Samples per window; a last partial window is left out.

    Returns
    -------
    cross, b_power, a_power : ndarray
        Each windows x channels.
    """
    n, m = a.shape
    nw = n // window
    x = np.asarray(a[:nw * window], dtype=np.float64).reshape(nw, window, m)
    y = np.asarray(b[:nw * window], dtype=np.float64).reshape(nw, window, m)
    return (np.einsum("wtc,wtc->wc", x, y), np.einsum("wtc,wtc->wc", y, y), np.einsum("wtc,wtc->wc", x, x))


def scale_samples(scale: np.ndarray, num_samples: int, window: int) -> np.ndarray:
    """Per-window scales as per-sample ones: linear between window centres, held beyond.

    Parameters
    ----------
    scale : ndarray
        Windows x channels.
    num_samples : int
        Samples of the record.
    window : int
        Samples per window.

    Returns
    -------
    ndarray
        Samples x channels.
    """
    nw, m = scale.shape
    if nw == 0:
        return np.ones((num_samples, m))
    centres = (np.arange(nw) + 0.5) * window
    t = np.arange(num_samples)
    out = np.ones((num_samples, m))
    for c in range(m):
        if np.any(scale[:, c] != 1.0):
            out[:, c] = np.interp(t, centres, scale[:, c])
    return out


def scale_in_place(x: np.ndarray, scale: np.ndarray, window: int) -> np.ndarray:
    """``x *= scale_samples(scale, len(x), window)`` a channel at a time, only where a channel's
    scale is not all 1: no record-sized array of scales (at 24 channels x 30 min, 177 MB each).

    Parameters
    ----------
    x : ndarray
        Samples x channels, float; changed in place.
    scale : ndarray
        Windows x channels.
    window : int
        Samples per window.

    Returns
    -------
    ndarray
        ``x``.
    """
    nw, m = scale.shape
    if nw == 0:
        return x
    centres = (np.arange(nw) + 0.5) * window
    t = np.arange(x.shape[0])
    for c in range(m):
        if np.any(scale[:, c] != 1.0):
            x[:, c] *= np.interp(t, centres, scale[:, c])
    return x
