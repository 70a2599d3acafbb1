"""The first step's shape correction: the initial playout extrapolated to target level.

The initial playout plays u0 = lambda Z r (``initial_level`` lambda, 10 %). Were the rig
homogeneous (its answer proportional to the drive's level), u0 / lambda would answer
y0 / lambda, and the classical step of that scaled problem, Z (r - y0 / lambda) (eq 3 on the
extrapolated pair), would be an iteration for free. QNILC's first step already takes the
*level* part of it: the complex gain per band alpha_b that the initial pair measured (eq 26 on
the pair, eq 20 with alpha in C). What a gain per band leaves is the **shape error**

    e_s = r / alpha_b - y0 / lambda      (per FFT line of band b, every response channel)

— the rig's answer at 10 % that no band gain explains: the model's error line by line and
between the channels (on the full vehicle, how the rear longitudinal forces answer the
vertical drives). The first step adds a share of Z e_s (``QnilcOptions.initial_shape``).

Two guards. The transducer noise in y0 is multiplied by 1 / lambda, so every band and channel
of e_s is weighted by max(0, 1 - N / S), S its power there and N the noise power of y0 / lambda
on as many lines, read above the control band, where the drive has no content (assumed white;
a rig's harmonics there only make the weight smaller); without lines above the band nothing
is corrected. And e_s is at most the channel's target RMS (a rig whose 10 % answer is nothing
like its full-level one does not get a first step far from the model's).

Records are samples x channels, spectra ``rfft`` lines x channels; the functions are pure.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .spectra import GROUP

__all__ = ["noise_power_per_line", "shape_error_lines"]

#: the top part of the lines above the control band left out of the noise floor (anti-alias
#: filter roll-off next to Nyquist)
NYQUIST_MARGIN = 0.1


def noise_power_per_line(spectrum: np.ndarray, band_index: np.ndarray,
                         margin: float = NYQUIST_MARGIN) -> Optional[np.ndarray]:
    """Per channel, the mean power |Y(f)|^2 of a response's lines above the control band.

    Parameters
    ----------
    spectrum : ndarray
        ``rfft`` lines x channels of the whole record (every line).
    band_index : ndarray
        Band of every line (-1: none, :func:`~ilc_drivefile.core.stepgains.band_lines`).
    margin : float
        Share of the lines above the band left out next to Nyquist.

    Returns
    -------
    ndarray or None
        Channels; None when no line lies above the band.
    """
    bands = np.asarray(band_index)[:spectrum.shape[0]]
    used = np.flatnonzero(bands >= 0)
    if used.size == 0:
        return None
    above = np.arange(int(used[-1]) + 1, spectrum.shape[0])
    above = above[:int(above.size * (1.0 - margin))]
    if above.size == 0:
        return None
    return np.mean(np.abs(spectrum[above]) ** 2, axis=0)


def shape_error_lines(target: np.ndarray, initial_response: np.ndarray, level: float,
                      band_gains: np.ndarray, band_index: np.ndarray) -> np.ndarray:
    """The initial playout's shape error e_s = r / alpha_b - y0 / lambda on the bands' lines.

    Noise-weighted per band and channel and bounded to each channel's target RMS (module
    docstring).

    Parameters
    ----------
    target : ndarray
        r on the played record (samples x channels).
    initial_response : ndarray
        y0, the answer to u0 = ``level`` Z r (samples x channels).
    level : float
        lambda, the initial playout's level (0 < level <= 1).
    band_gains : ndarray
        alpha_b, the complex gain per band the initial pair measured (eq 26 on the pair);
        a band with alpha_b = 0 (no descent) gets no shape correction.
    band_index : ndarray
        Band of every FFT line (-1: none), as the band gains use.

    Returns
    -------
    ndarray
        complex, lines x channels, on the record's first L lines (L: the last band's last
        line + 1); zero on lines of no band.
    """
    n, m = target.shape
    bands = np.asarray(band_index)
    used = np.flatnonzero(bands >= 0)
    lines = int(used[-1]) + 1 if used.size else 0
    out = np.zeros((lines, m), dtype=np.complex128)
    if lines == 0:
        return out
    gains = np.asarray(band_gains, dtype=np.complex128)
    inverse = np.where(np.abs(gains) > 0, 1.0 / np.where(gains == 0, 1.0, gains), 0.0)
    sel = bands[:lines]
    per_line = np.where(sel >= 0, inverse[np.clip(sel, 0, None)], 0.0)
    nb = int(sel.max()) + 1
    counts = np.bincount(sel[sel >= 0], minlength=nb)
    for c in range(0, m, GROUP):
        cols = slice(c, min(c + GROUP, m))
        r = np.fft.rfft(target[:, cols], axis=0)
        y = np.fft.rfft(initial_response[:, cols], axis=0) / level
        noise = noise_power_per_line(y, bands)
        e = r[:lines] * per_line[:, None] - y[:lines]
        e[(sel < 0) | (per_line == 0)] = 0.0                 # no band, or a band with no descent
        power = np.zeros((nb, e.shape[1]))
        for j in range(e.shape[1]):
            power[:, j] = np.bincount(sel[sel >= 0], weights=np.abs(e[sel >= 0, j]) ** 2, minlength=nb)
        if noise is None:
            weight = np.zeros_like(power)
        else:
            floor = counts[:, None] * noise[None, :]
            weight = np.clip(1.0 - floor / np.where(power > 0, power, np.inf), 0.0, 1.0)
        e[sel >= 0] *= weight[sel[sel >= 0]]
        # bounded to the target's RMS per channel (Parseval on the same lines)
        target_power = np.sum(np.abs(r) ** 2, axis=0)
        shape_power = np.sum(np.abs(e) ** 2, axis=0)
        e *= np.minimum(1.0, np.sqrt(target_power / np.where(shape_power > 0, shape_power, np.inf)))[None, :]
        out[:, cols] = e
    return out
