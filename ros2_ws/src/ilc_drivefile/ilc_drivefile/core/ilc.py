"""ILC updates on whole records: classical offline ILC and the QNILC pieces (paper III-IV).

Signals are real time histories (samples x channels). Per-line matrices (impedance,
FRF) are given on the record's own FFT lines, ``numpy.fft.rfftfreq(num_samples, dt)``:
shape (L, N, M) for an impedance mapping M response channels to N drive channels.
The gains a QNILC step measures from a played pair and plays are in :mod:`.stepgains`.
"""
from __future__ import annotations

from typing import Optional, Protocol

import numpy as np

from .spectra import inband_spectrum, record_from_lines


class RecordOperator(Protocol):
    """A per-line operator applied to whole records, e.g. :class:`~ilc_drivefile.core.impedance.Impedance`."""

    def apply(self, x: np.ndarray, band_scale: "Optional[BandScale]" = None) -> np.ndarray: ...


#: (band index per FFT line, scale per band x channel): the input's spectrum scaled band by
#: band and channel by channel before a per-line operator (:func:`apply_lines`)
BandScale = tuple[np.ndarray, np.ndarray]


#: FFT lines per block of the per-line products (temporaries of a block: lines x N x M)
LINE_BLOCK = 4096


def apply_lines(lines: np.ndarray, x: np.ndarray, band_scale: Optional[BandScale] = None) -> np.ndarray:
    """Filter the record ``x`` (samples x M) by the per-line matrix ``lines`` (L, N, M).

    y = IFFT(H(f) X(f)), the product taken on each FFT line; this treats the record as
    periodic, which is why targets and drives carry ramps at both ends. ``lines`` may cover
    only the first L of the record's lines (the rest are zero). Only those lines of X are
    made (:mod:`.spectra`), at the precision of ``lines``. ``band_scale`` = (band index per
    line, scale per band x channel): X is scaled by it band by band first (in place, on the
    band's contiguous lines; lines outside every band as they are).
    """
    return apply_to_spectrum(lines, inband_spectrum(x, lines.shape[0], dtype=_work_dtype(lines)), x.shape[0],
                             band_scale)


def apply_to_spectrum(lines: np.ndarray, spectrum: np.ndarray, num_samples: int,
                      band_scale: Optional[BandScale] = None) -> np.ndarray:
    """:func:`apply_lines` for a record given by its spectrum on the first L lines (L, M), at
    the precision of ``lines``; ``spectrum`` is not changed."""
    spec = np.asarray(spectrum)[:lines.shape[0]]
    if band_scale is not None:
        spec = np.array(spec, dtype=_work_dtype(lines))         # scaled below: a copy
        scale_bands(spec, *band_scale)
    else:
        spec = spec.astype(_work_dtype(lines), copy=False)
    return record_from_lines(line_matvec(lines, spec), num_samples)


def scale_bands(spectrum: np.ndarray, band_index: np.ndarray, scale: np.ndarray) -> None:
    """``spectrum`` (lines x channels) times ``scale[b]`` (per channel) on the lines of band b, in place.

    The bands of :func:`.stepgains.band_lines` are contiguous, ascending line ranges.
    """
    bands = np.asarray(band_index)[:spectrum.shape[0]]
    for b in range(np.asarray(scale).shape[0]):
        rows = np.flatnonzero(bands == b)
        if rows.size:
            spectrum[rows[0]:rows[-1] + 1] *= np.asarray(scale[b], dtype=np.float64).astype(spectrum.real.dtype)


def _work_dtype(lines: np.ndarray) -> type:
    return lines.dtype.type if np.issubdtype(lines.dtype, np.complexfloating) else np.complex128


def line_matvec(lines: np.ndarray, vectors: np.ndarray, block: int = LINE_BLOCK) -> np.ndarray:
    """``out[l] = lines[l] @ vectors[l]`` for every line: (L, N, M) x (L, M) -> (L, N).

    Computed in blocks of lines so the temporaries stay small for long records, at the
    precision of ``lines`` (complex64 lines take the vectors to complex64 block by block,
    rather than a complex128 copy of the lines); the result has the common dtype.
    """
    out = np.empty((lines.shape[0], lines.shape[1]), dtype=np.result_type(lines.dtype, vectors.dtype))
    work = _work_dtype(lines) if np.iscomplexobj(lines) else out.dtype
    for a in range(0, lines.shape[0], block):
        b = min(a + block, lines.shape[0])
        v = vectors[a:b].astype(work, copy=False)
        out[a:b] = np.matmul(lines[a:b], v[:, :, None])[..., 0]
    return out


def search_direction(impedance: "np.ndarray | RecordOperator", error: np.ndarray,
                     band_scale: Optional[BandScale] = None) -> np.ndarray:
    """Search direction d_k = Z_k e_k (paper eqs 13-14; the classical correction of eq 3).

    ``impedance`` is an :class:`~ilc_drivefile.core.impedance.Impedance` (any
    :class:`RecordOperator`) or per-line matrices
    (L, N, M) on the record's first L FFT lines. ``band_scale``: e's spectrum scaled per band
    and channel first (:func:`apply_lines`).
    """
    if isinstance(impedance, np.ndarray):
        return apply_lines(impedance, error, band_scale)
    if band_scale is None:
        return impedance.apply(error)
    return impedance.apply(error, band_scale)


def classical_update(drive: np.ndarray, impedance_lines: "np.ndarray | RecordOperator", error: np.ndarray,
                     gain: float, taper: np.ndarray | None = None) -> np.ndarray:
    """Classical offline ILC: u_{k+1} = u_k + alpha Z e_k (paper eq 3).

    ``taper`` (per sample) keeps the correction at zero in a drive's lead-in and lead-out.
    """
    d = search_direction(impedance_lines, error)
    if taper is not None:
        d = d * taper[:, None]
    return drive + gain * d


def weighted_inner(a: np.ndarray, b: np.ndarray, weights: np.ndarray) -> float:
    """<a, b> = sum over samples and channels of w_c^2 a b (real signals; Parseval of eq 10's norm).

    Per-channel sums by ``einsum`` (no samples x channels temporary).
    """
    w2 = np.asarray(weights, dtype=np.float64) ** 2
    return float(np.einsum("ij,ij->j", a, b) @ w2)


def optimal_gain(error: np.ndarray, estimating_increment: np.ndarray, step: float,
                 weights: np.ndarray) -> float:
    """Learning gain from the estimating playout: alpha_k = lambda <e_hat, e_k> / <e_hat, e_hat> (eq 26).

    ``estimating_increment`` is e_hat = y_hat - y_k, the response change caused by the
    estimating drive u_k + lambda d_k (eqs 22-25). Returns NaN if e_hat is zero.
    """
    den = weighted_inner(estimating_increment, estimating_increment, weights)
    if not den > 0:
        return float("nan")
    return step * weighted_inner(estimating_increment, error, weights) / den


def exact_line_search_gain(error: np.ndarray, g_direction: np.ndarray, weights: np.ndarray) -> float:
    """Exact line-search gain alpha = <G d, e> / <G d, G d> (eq 21), for a known plant response G d."""
    return weighted_inner(g_direction, error, weights) / weighted_inner(g_direction, g_direction, weights)


def broyden_update(impedance_lines: np.ndarray, drive_step: np.ndarray, response_step: np.ndarray, *,
                   min_relative_energy: float = 1e-4, min_cosine: float = 1e-3,
                   max_relative_correction: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Broyden update of the impedance on every FFT line (paper eq 19), on a copy.

    Z_{k+1} = (I + (s - Z dy) s^H / (s^H Z dy)) Z, with s = FFT(u_{k+1} - u_k) and
    dy = FFT(y_{k+1} - y_k) on each line, so that the secant condition Z_{k+1} dy = s
    holds on every updated line. ``impedance_lines`` (L, N, M) covers the record's first L
    lines. Returns the new lines and the boolean mask of updated lines; see
    :func:`broyden_lines` for the lines skipped.
    """
    out = impedance_lines.copy()
    n = out.shape[0]
    dt = out.dtype.type
    mask = broyden_lines(out, inband_spectrum(drive_step, n, dt), inband_spectrum(response_step, n, dt),
                         min_relative_energy=min_relative_energy, min_cosine=min_cosine,
                         max_relative_correction=max_relative_correction)
    return out, mask


def active_lines(lines: np.ndarray, block: int = LINE_BLOCK) -> np.ndarray:
    """Which lines of ``lines`` (L, N, M) are not all zero, block by block."""
    out = np.empty(lines.shape[0], dtype=bool)
    for a in range(0, lines.shape[0], block):
        out[a:a + block] = np.any(lines[a:a + block] != 0, axis=(1, 2))
    return out


def broyden_lines(lines: np.ndarray, s: np.ndarray, dy: np.ndarray, *, min_relative_energy: float = 1e-4,
                  min_cosine: float = 1e-3, max_relative_correction: float = np.inf,
                  block: int = LINE_BLOCK, active: Optional[np.ndarray] = None) -> np.ndarray:
    """Eq 19 in place on per-line matrices ``lines`` (L, N, M), given the spectra s (L, N), dy (L, M).

    Lines are skipped (left unchanged) where they carry little energy (|s|^2 below
    ``min_relative_energy`` times the largest active line's), where the denominator is
    small (|s^H Z dy| < ``min_cosine`` |s| |Z dy|), where Z is zero (outside the control
    band) and where the measured secant disagrees with the model by more than
    ``max_relative_correction`` (|s - Z dy| > that times |s|: more likely noise or a
    nonlinear product from other lines than a model error). The denominator is s^H Z dy:
    the printed <Z dy, s> is its complex conjugate, and only s^H Z dy makes the secant
    condition Z_{k+1} dy = s hold. Works in blocks of lines, in place and at the precision
    of ``lines`` (no copy of Z); skipped lines get a zero correction. ``active``: the lines
    where Z is not zero, if known (:func:`active_lines` otherwise: one pass over Z). Returns
    the mask of updated lines.
    """
    n_lines = lines.shape[0]
    s = s.astype(lines.dtype, copy=False)
    dy = dy.astype(lines.dtype, copy=False)
    s_norm2 = np.sum(s.real.astype(np.float64) ** 2 + s.imag.astype(np.float64) ** 2, axis=1)
    active = active_lines(lines, block) if active is None else active
    floor = min_relative_energy * (s_norm2[active].max() if active.any() else 0.0)
    mask = np.zeros(n_lines, dtype=bool)
    for a in range(0, n_lines, block):
        b = min(a + block, n_lines)
        z, sb = lines[a:b], s[a:b]
        zdy = np.matmul(z, dy[a:b, :, None])[..., 0]                   # Z dy, (l, N)
        den = np.sum(sb.conj() * zdy, axis=1)                          # s^H Z dy
        zdy_norm = np.sqrt(np.sum(np.abs(zdy) ** 2, axis=1))
        corr = np.sqrt(np.sum(np.abs(sb - zdy) ** 2, axis=1))
        sn = np.sqrt(s_norm2[a:b])
        m = (active[a:b] & (s_norm2[a:b] > floor) & (np.abs(den) > min_cosine * sn * zdy_norm)
             & (corr <= max_relative_correction * sn) & (np.abs(den) > 0))
        mask[a:b] = m
        if not m.any():
            continue
        # (I + (s - Z dy) s^H / den) Z  ==  Z + outer((s - Z dy) / den, s^H Z); zero where skipped
        coef = np.where(m, 1.0 / np.where(m, den, 1.0), 0.0).astype(lines.dtype)
        left = (sb - zdy) * coef[:, None]                              # (l, N)
        sh_z = np.matmul(sb.conj()[:, None, :], z)[:, 0, :]            # s^H Z, (l, M)
        for i in range(z.shape[1]):                                    # row by row: no (l, N, M) temporary
            z[:, i, :] += left[:, i, None] * sh_z
    return mask



class TrackingError:
    """e = r - y on a played record (the e of eqs 10 and 26), made a group of channels at a time.

    The complex band gains need e's spectrum one channel at a time, so at full-vehicle scale
    the record-sized e (177 MB for 24 channels x 30 min at 512 Hz) is never held;
    ``np.asarray(error)`` makes it whole where a function needs every channel at once.

    Parameters
    ----------
    target : ndarray, shape (section samples, channels)
        r on the target section.
    section : slice
        Where the target sits in the played record (between lead-in and lead-out).
    response : ndarray, shape (samples, channels)
        y, the whole played record.
    """

    def __init__(self, target: np.ndarray, section: slice, response: np.ndarray) -> None:
        self.target, self.section, self.response = target, section, response
        self.shape = response.shape
        self.size = response.size

    def columns(self, cols: slice) -> np.ndarray:
        """e[:, cols] as a new array."""
        e = np.negative(self.response[:, cols])
        e[self.section] += self.target[:, cols]
        return e

    def __getitem__(self, key: tuple) -> np.ndarray:
        """``e[:, cols]`` (the only indexing the per-channel transforms use)."""
        rows, cols = key
        if rows != slice(None):
            raise IndexError("a TrackingError is indexed by whole columns: e[:, cols]")
        return self.columns(cols)

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        e = self.columns(slice(None))
        return e if dtype is None else e.astype(dtype, copy=False)


class RecordDifference:
    """``a - b`` of two equally shaped records, made a group of channels at a time.

    What eq 19 needs of a drive step s = u_{k+1} - u_k is its spectrum on the in-band lines,
    taken one channel at a time (:func:`~ilc_drivefile.core.spectra.inband_spectrum`), so the
    record-sized difference is never held; ``np.asarray`` makes it whole.
    """

    def __init__(self, a: np.ndarray, b: np.ndarray) -> None:
        if a.shape != b.shape:
            raise ValueError(f"records of shapes {a.shape} and {b.shape}")
        self.a, self.b = a, b
        self.shape = a.shape
        self.size = a.size

    def __getitem__(self, key: tuple) -> np.ndarray:
        """``(a - b)[:, cols]``."""
        rows, cols = key
        if rows != slice(None):
            raise IndexError("a RecordDifference is indexed by whole columns: d[:, cols]")
        return self.a[:, cols] - self.b[:, cols]

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        d = self.a - self.b
        return d if dtype is None else d.astype(dtype, copy=False)
