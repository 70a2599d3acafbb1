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
vertical drives). The first step adds a share of Z e_s (``InitialShapeOptions.share``,
:mod:`.campaign.shapers.initialshape`).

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

from .stepgains import band_sums

__all__ = ["noise_power_per_line", "shape_error_lines"]


def noise_power_per_line(inband_power: np.ndarray, total_power: np.ndarray, num_samples: int,
                         lines: int) -> Optional[np.ndarray]:
    """Per channel, the mean power |Y(f)|^2 of a response's FFT lines above the control band.

    Parameters
    ----------
    inband_power : ndarray
        Per channel, sum of |Y(f)|^2 over the first ``lines`` lines (the bands').
    total_power : ndarray
        Per channel, the same over every line (:func:`~ilc_drivefile.core.spectra.line_power`).
    num_samples : int
        Samples of the record.
    lines : int
        Lines up to the last band's.

    Returns
    -------
    ndarray or None
        Channels; None when no line lies above the band.
    """
    above = num_samples // 2 + 1 - int(lines)
    if above <= 0:
        return None
    return np.maximum(np.asarray(total_power, dtype=np.float64) - inband_power, 0.0) / above


def shape_error_lines(target_lines: np.ndarray, initial_lines: np.ndarray, level: float,
                      band_gains: np.ndarray, band_index: np.ndarray, noise_power: Optional[np.ndarray],
                      target_power: np.ndarray) -> np.ndarray:
    """The initial playout's shape error e_s = r / alpha_b - y0 / lambda on the bands' lines.

    Noise-weighted per band and channel and bounded to each channel's target RMS (module
    docstring).

    Parameters
    ----------
    target_lines, initial_lines : ndarray
        R and Y0, the spectra (``rfft`` lines x channels) of the target on the played record
        and of the initial playout's response (the answer to u0 = ``level`` Z r), on at least
        the bands' lines.
    level : float
        lambda, the initial playout's level (0 < level <= 1).
    band_gains : ndarray
        alpha_b, the complex gain per band the initial pair measured (eq 26 on the pair); a
        band with alpha_b = 0 (no descent) gets no shape correction.
    band_index : ndarray
        Band of every FFT line (-1: none), as the band gains use; longer than the spectra is allowed.
    noise_power : ndarray or None
        Per channel, Y0's mean power per line above the band (:func:`noise_power_per_line`);
        None: no floor can be read, nothing is corrected.
    target_power : ndarray
        Per channel, R's power over every line (the bound).

    Returns
    -------
    ndarray
        complex, lines x channels on the first L lines (L: the last band's last line + 1);
        zero on lines of no band. The mean line is real, as a record's is.
    """
    bands = np.asarray(band_index)
    used = np.flatnonzero(bands >= 0)
    lines = int(used[-1]) + 1 if used.size else 0
    m = target_lines.shape[1]
    if lines == 0 or noise_power is None:
        return np.zeros((lines, m), dtype=np.complex128)
    sel = bands[:lines]
    gains = np.asarray(band_gains, dtype=np.complex128)
    inverse = np.where(gains != 0, 1.0 / np.where(gains == 0, 1.0, gains), 0.0)
    per_line = np.where(sel >= 0, inverse[np.clip(sel, 0, None)], 0.0)
    e = target_lines[:lines] * per_line[:, None] - initial_lines[:lines] / level
    e[per_line == 0] = 0.0                                   # no band, or a band with no descent
    e[0] = e[0].real
    inside = sel >= 0
    idx = sel[inside]
    power = band_sums(e, e, sel)[2]                          # per band x channel
    counts = np.bincount(idx, minlength=power.shape[0])
    floor = counts[:, None] * (np.asarray(noise_power, dtype=np.float64) / level ** 2)[None, :]
    weight = np.clip(1.0 - floor / np.where(power > 0, power, np.inf), 0.0, 1.0)
    e[inside] *= weight[idx]
    shape_power = np.sum(np.abs(e) ** 2, axis=0)
    e *= np.minimum(1.0, np.sqrt(np.asarray(target_power, dtype=np.float64)
                                 / np.where(shape_power > 0, shape_power, np.inf)))[None, :]
    return e
