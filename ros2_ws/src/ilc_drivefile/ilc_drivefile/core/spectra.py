"""A record's spectrum on its first lines only, and back (the per-line products of eqs 13-14 and 19).

The impedance and the FFT-line gains are zero above the control band, so the campaign needs a
record's spectrum only on its first L FFT lines (about a fifth of them for a 50 Hz band at
512 Hz) and turns per-line products on those lines back into records. Transforming
:data:`GROUP` (:data:`GROUP_BACK`) channels at a time keeps the temporaries at a few channels'
spectra instead of the whole record's (177 MB for 24 x 30 min at 512 Hz), and a group's samples
share their cache lines. The numbers are those of ``numpy.fft.rfft``/``irfft``. The functions
are pure: a spectrum a QNILC step needs twice is kept by that step
(:class:`~ilc_drivefile.core.campaign.pair.Pair`), not here.
"""
from __future__ import annotations

import numpy as np

#: channels transformed together by the forward transforms: one (the smallest temporaries, 7 MB
#: for a channel of 30 min at 512 Hz, where the campaign's memory peaks)
GROUP = 1
#: channels transformed back together: eight, whose samples fill a row's 64-byte cache line (one
#: channel at a time writes every cache line of the record 24 times: 0.48 s against 0.14 s)
GROUP_BACK = 8


def _rfft_lines(x: np.ndarray, lines: int, dtype: type = np.complex128) -> np.ndarray:
    out = np.empty((lines, x.shape[1]), dtype=dtype)
    for c in range(0, x.shape[1], GROUP):
        out[:, c:c + GROUP] = np.fft.rfft(x[:, c:c + GROUP], axis=0)[:lines]
    return out


def inband_spectrum(x: np.ndarray, lines: int, dtype: type = np.complex128) -> np.ndarray:
    """``numpy.fft.rfft(x, axis=0)[:lines]`` (samples x channels -> lines x channels) as ``dtype``,
    :data:`GROUP` channels at a time (``x`` may be any object indexed ``x[:, cols]``)."""
    total = x.shape[0] // 2 + 1
    if not 0 <= lines <= total:
        raise ValueError(f"{lines} lines for a record with {total} FFT lines")
    return _rfft_lines(x, lines, dtype)


def line_power(x: np.ndarray) -> np.ndarray:
    """Per channel, sum over every FFT line of |rfft(x)|^2, from the samples (Parseval).

    One-sided: (n sum x^2 + |X_0|^2 + |X_n/2|^2) / 2 (the Nyquist line only for even n);
    one pass over ``x`` (samples x channels), no transform.
    """
    n = x.shape[0]
    nyq = (x[0::2].sum(axis=0) - x[1::2].sum(axis=0)) ** 2 if n % 2 == 0 else 0.0
    return 0.5 * (n * np.einsum("ij,ij->j", x, x) + x.sum(axis=0) ** 2 + nyq)


def record_from_lines(spectrum: np.ndarray, num_samples: int) -> np.ndarray:
    """``numpy.fft.irfft`` of a spectrum given on its first lines (zero above): lines -> samples, per channel."""
    total = num_samples // 2 + 1
    lines = spectrum.shape[0]
    if lines > total:
        raise ValueError(f"{lines} lines for a record with {total} FFT lines")
    out = np.empty((num_samples, spectrum.shape[1]))
    buf = np.zeros((total, min(GROUP_BACK, spectrum.shape[1])), dtype=np.complex128)
    for c in range(0, spectrum.shape[1], GROUP_BACK):
        g = min(GROUP_BACK, spectrum.shape[1] - c)
        buf[:lines, :g] = spectrum[:, c:c + g]
        out[:, c:c + g] = np.fft.irfft(buf[:, :g], n=num_samples, axis=0)
    return out


def filter_by_lines(x: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``irfft(rfft(x, axis=0) * scale[:, None])``: a record filtered by a per-line factor (one per FFT line).

    Only the lines up to the last non-zero factor are transformed back.
    """
    nz = np.flatnonzero(scale)
    lines = int(nz[-1]) + 1 if nz.size else 0
    spec = _rfft_lines(x, lines)
    spec *= scale[:lines, None]
    return record_from_lines(spec, x.shape[0])
