"""A record's spectrum on its first lines only, and back (the per-line products of eqs 13-14 and 19).

The impedance and the FRF are zero above the control band, so the campaign needs a record's
spectrum only on its first L FFT lines (about a fifth of them for a 50 Hz band at 512 Hz) and
turns per-line products on those lines back into records. Transforming one channel at a
time keeps the temporaries at one channel's spectrum instead of the whole record's (177 MB
for 24 x 30 min at 512 Hz) at the same speed as one multi-channel FFT; the numbers are those
of ``numpy.fft.rfft``/``irfft`` on the whole record.
"""
from __future__ import annotations

import numpy as np


def inband_spectrum(x: np.ndarray, lines: int, dtype: type = np.complex128) -> np.ndarray:
    """``numpy.fft.rfft(x, axis=0)[:lines]`` (samples x channels -> lines x channels) as ``dtype``."""
    total = x.shape[0] // 2 + 1
    if not 0 <= lines <= total:
        raise ValueError(f"{lines} lines for a record with {total} FFT lines")
    out = np.empty((lines, x.shape[1]), dtype=dtype)
    for c in range(x.shape[1]):
        out[:, c] = np.fft.rfft(x[:, c])[:lines]
    return out


def record_from_lines(spectrum: np.ndarray, num_samples: int) -> np.ndarray:
    """``numpy.fft.irfft`` of a spectrum given on the first lines (zero above): lines x channels -> samples x channels."""
    total = num_samples // 2 + 1
    lines = spectrum.shape[0]
    if lines > total:
        raise ValueError(f"{lines} lines for a record with {total} FFT lines")
    out = np.empty((num_samples, spectrum.shape[1]))
    col = np.zeros(total, dtype=np.complex128)
    for c in range(spectrum.shape[1]):
        col[:lines] = spectrum[:, c]
        out[:, c] = np.fft.irfft(col, n=num_samples)
    return out


def filter_by_lines(x: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``irfft(rfft(x, axis=0) * scale[:, None])``: a record filtered by a per-line factor (one per FFT line).

    Only the lines up to the last non-zero factor are transformed back; one channel at a time.
    """
    nz = np.flatnonzero(scale)
    lines = int(nz[-1]) + 1 if nz.size else 0
    out = np.empty(x.shape)
    total = x.shape[0] // 2 + 1
    col = np.zeros(total, dtype=np.complex128)
    for c in range(x.shape[1]):
        col[:lines] = np.fft.rfft(x[:, c])[:lines] * scale[:lines]
        out[:, c] = np.fft.irfft(col, n=x.shape[0])
    return out
