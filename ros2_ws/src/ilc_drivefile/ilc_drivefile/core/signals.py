"""Excitation signals, tapers and the error metric."""
from __future__ import annotations

import numpy as np


#: rows per chunk of the chunked sums (temporaries of chunk x channels)
CHUNK_ROWS = 65536


def sum_squared_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per channel sum over samples of (a - b)^2, in chunks of rows (no samples x channels copy)."""
    out = np.zeros(a.shape[1])
    for i in range(0, a.shape[0], CHUNK_ROWS):
        d = a[i:i + CHUNK_ROWS] - b[i:i + CHUNK_ROWS]
        out += np.einsum("ij,ij->j", d, d)
    return out


def relative_rms_error_pct(target: np.ndarray, response: np.ndarray) -> np.ndarray:
    """Relative RMS error per channel in percent (paper eq 39).

    ``target`` and ``response`` are samples x channels; a channel whose target is all zero
    reports the absolute RMS error as infinity unless the response is also zero (0 %).
    """
    target = np.asarray(target, dtype=np.float64)
    response = np.asarray(response, dtype=np.float64)
    if target.shape != response.shape:
        raise ValueError(f"target shape {target.shape} != response shape {response.shape}")
    if target.ndim == 1:
        return relative_rms_error_pct(target[:, None], response[:, None])[0]
    n = target.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.sqrt(sum_squared_difference(target, response) / n)
        ref = np.sqrt(np.einsum("ij,ij->j", target, target) / n)
        pct = np.where(ref > 0, 100.0 * err / np.where(ref > 0, ref, 1.0), np.where(err > 0, np.inf, 0.0))
    return pct


def cosine_taper(num_samples: int, ramp_samples: int) -> np.ndarray:
    """Window that rises 0 -> 1 over ``ramp_samples`` (raised cosine), stays 1, falls back to 0."""
    w = np.ones(num_samples)
    r = int(min(max(ramp_samples, 0), num_samples // 2))
    if r > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(r) / r)
        w[:r] = ramp
        w[num_samples - r:] = ramp[::-1]
    return w


def white_pink_noise(num_samples: int, num_channels: int, sample_rate: float, *,
                     f_min: float, f_corner: float, f_max: float, rms: np.ndarray,
                     rng: np.random.Generator, ramp_s: float = 1.0) -> np.ndarray:
    """Uncorrelated white-pink random noise for identification (paper section V, [3]).

    The power spectral density is flat from ``f_min`` to ``f_corner`` (white) and falls as
    1/f from ``f_corner`` to ``f_max`` (pink); it is zero outside [f_min, f_max]. Each
    channel is an independent Gaussian process scaled to its ``rms`` (samples x channels),
    with cosine ramps of ``ramp_s`` at both ends so the rig starts and stops at rest.
    """
    rms = np.broadcast_to(np.asarray(rms, dtype=np.float64), (num_channels,))
    freqs = np.fft.rfftfreq(num_samples, 1.0 / sample_rate)
    psd = np.zeros_like(freqs)
    white = (freqs >= f_min) & (freqs <= f_corner)
    pink = (freqs > f_corner) & (freqs <= f_max)
    psd[white] = 1.0
    psd[pink] = f_corner / freqs[pink]
    amp = np.sqrt(psd)
    spec = (rng.standard_normal((freqs.size, num_channels))
            + 1j * rng.standard_normal((freqs.size, num_channels))) * amp[:, None]
    x = np.fft.irfft(spec, n=num_samples, axis=0)
    x *= cosine_taper(num_samples, int(round(ramp_s * sample_rate)))[:, None]
    x -= x.mean(axis=0)
    x *= cosine_taper(num_samples, int(round(ramp_s * sample_rate)))[:, None]
    cur = np.sqrt(np.mean(x ** 2, axis=0))
    cur[cur == 0] = 1.0
    return x * (rms / cur)


def band_limited_noise(num_samples: int, num_channels: int, sample_rate: float, *,
                       f_lo: float, f_hi: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise with a flat spectrum in [f_lo, f_hi] and unit RMS per channel."""
    freqs = np.fft.rfftfreq(num_samples, 1.0 / sample_rate)
    mask = (freqs >= f_lo) & (freqs <= f_hi)
    spec = (rng.standard_normal((freqs.size, num_channels))
            + 1j * rng.standard_normal((freqs.size, num_channels))) * mask[:, None]
    x = np.fft.irfft(spec, n=num_samples, axis=0)
    s = np.sqrt(np.mean(x ** 2, axis=0))
    s[s == 0] = 1.0
    return x / s
