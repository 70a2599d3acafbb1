"""FRF identification (H1, Welch averaging) and the regularised SVD impedance."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FrfEstimate:
    """An identified FRF matrix: ``frf[f, m, a]`` maps drive a to response m at ``freqs[f]``."""

    freqs: np.ndarray          # Hz, (F,)
    frf: np.ndarray            # (F, M, N) complex
    coherence: np.ndarray      # (F, M) multiple coherence of each response, 0..1
    drive_rms: np.ndarray      # (N,) RMS of the identification drive
    response_rms: np.ndarray   # (M,) RMS of the identification response
    averages: int


#: spectra of the segments held at once by :func:`h1_frf`, bytes (the sums are streamed over blocks)
SEGMENT_BLOCK_BYTES = 1 << 25


def _window(name: str, nfft: int) -> np.ndarray:
    """The periodic (FFT) window ``name`` of ``nfft`` samples: Hann here, others by scipy.signal
    (imported only then: it costs 75 MB of memory)."""
    if name in ("hann", "hanning"):
        return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(nfft) / nfft)
    from scipy.signal import get_window
    return get_window(name, nfft)


def _segments(x: np.ndarray, starts: np.ndarray, nfft: int, window: np.ndarray) -> np.ndarray:
    """Detrended (mean-removed), windowed spectra of the segments at ``starts``: (F, channels, segments)."""
    idx = starts[:, None] + np.arange(nfft)[None, :]
    seg = x[idx]                               # (S, nfft, C)
    seg -= seg.mean(axis=1, keepdims=True)
    seg *= window[None, :, None]
    return np.ascontiguousarray(np.fft.rfft(seg, axis=1).transpose(1, 2, 0))


def h1_frf(drive: np.ndarray, response: np.ndarray, sample_rate: float, *,
           nfft: int = 1024, overlap: float = 0.5, window: str = "hann") -> FrfEstimate:
    """H1 estimate of the MIMO FRF matrix, G = S_yu S_uu^-1 (paper eq 1, section V, [3]).

    S_yu[m, a] = E[Y_m conj(U_a)] and S_uu[a, b] = E[U_a conj(U_b)], averaged over
    Hann-windowed segments of ``nfft`` samples with ``overlap``. Also returns each
    response's multiple coherence (G S_uu G^H)_mm / S_yy,mm. The sums are accumulated over
    blocks of segments with one matmul per line and block (the segments' spectra are never
    all held at once), so a long or wide identification costs its spectra of one block.
    """
    drive = np.asarray(drive, dtype=np.float64)
    response = np.asarray(response, dtype=np.float64)
    if drive.ndim != 2 or response.ndim != 2 or drive.shape[0] != response.shape[0]:
        raise ValueError(f"drive {drive.shape} and response {response.shape} must be samples x channels "
                         "of equal length")
    if drive.shape[0] < nfft:
        raise ValueError(f"identification record of {drive.shape[0]} samples is shorter than nfft={nfft}")
    step = max(1, int(round(nfft * (1.0 - overlap))))
    win = _window(window, nfft)
    n, m = drive.shape[1], response.shape[1]
    nf = nfft // 2 + 1
    starts = np.arange(0, drive.shape[0] - nfft + 1, step)
    per_block = max(1, SEGMENT_BLOCK_BYTES // (16 * nf * (n + m) + 8 * nfft * (n + m)))
    s_yu = np.zeros((nf, m, n), dtype=np.complex128)
    s_uu = np.zeros((nf, n, n), dtype=np.complex128)
    s_yy = np.zeros((nf, m))
    for a in range(0, starts.size, per_block):
        block = starts[a:a + per_block]
        u = _segments(drive, block, nfft, win)       # (F, N, S)
        y = _segments(response, block, nfft, win)    # (F, M, S)
        uh = np.conj(u.transpose(0, 2, 1))           # (F, S, N)
        s_yu += np.matmul(y, uh)
        s_uu += np.matmul(u, uh)
        s_yy += np.sum(y.real ** 2 + y.imag ** 2, axis=2)
    # G S_uu = S_yu  ->  G = S_yu S_uu^-1, solved per line via the transposed system
    reg = 1e-12 * np.trace(s_uu, axis1=1, axis2=2).real[:, None, None] * np.eye(n) / n
    frf = np.linalg.solve(np.swapaxes(s_uu + reg, 1, 2), np.swapaxes(s_yu, 1, 2))
    frf = np.swapaxes(frf, 1, 2)
    explained = np.sum((np.matmul(frf, s_uu) * frf.conj()).real, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = np.where(s_yy > 0, explained / s_yy, 0.0)
    freqs = np.fft.rfftfreq(nfft, 1.0 / sample_rate)
    return FrfEstimate(freqs=freqs, frf=np.ascontiguousarray(frf), coherence=np.clip(coh, 0.0, 1.0),
                       drive_rms=np.sqrt(np.mean((drive - drive.mean(0)) ** 2, axis=0)),
                       response_rms=np.sqrt(np.mean((response - response.mean(0)) ** 2, axis=0)),
                       averages=int(starts.size))


def impedance(frf: np.ndarray, freqs: np.ndarray, *, band: tuple[float, float],
              drive_scale: np.ndarray, response_scale: np.ndarray,
              rcond: float = 1e-3, hold_below_band: bool = True) -> np.ndarray:
    """Impedance matrix Z = G^+ by a scaled, truncated SVD (paper eq 2).

    Drives and responses are first normalised by their full scales so that channels in
    N and mm weigh alike: Z = S_u (S_y^-1 G S_u)^+ S_y^-1. Singular values below
    ``rcond`` times the largest of their line are dropped. Z is zero above ``band``
    (no correction where the FRF was not excited). Below the band, where the noise has
    no energy and H1 is unreliable, Z is held at the real part of its lowest in-band
    line when ``hold_below_band`` (the quasi-static impedance, so slow manoeuvre loads
    and the target's mean are corrected too), or zero otherwise. Returns (F, N, M) complex.
    """
    su = np.asarray(drive_scale, dtype=np.float64)
    sy = np.asarray(response_scale, dtype=np.float64)
    g_scaled = frf / sy[None, :, None] * su[None, None, :]
    u, s, vh = np.linalg.svd(g_scaled, full_matrices=False)
    keep = s > rcond * s[:, :1]
    s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    z_scaled = np.einsum("fji,fj,fkj->fik", vh.conj(), s_inv, u.conj())  # V diag(1/s) U^H
    z = z_scaled * su[None, :, None] / sy[None, None, :]
    inband = (freqs >= band[0]) & (freqs <= band[1])
    below = freqs < band[0]
    first = int(np.argmax(inband)) if inband.any() else None
    z[~inband] = 0.0
    if hold_below_band and first is not None:
        z[below] = z[first].real
    return z


def _interval_runs(freqs: np.ndarray, new_freqs: np.ndarray) -> list[tuple[int, int, int, np.ndarray]]:
    """The sorted ``new_freqs`` inside [freqs[0], freqs[-1]] grouped by FRF interval:
    (first, stop, j, w) with new lines [first, stop) between freqs[j] and freqs[j + 1] at weights w."""
    if freqs.size < 2:
        raise ValueError("interpolation needs at least two lines")
    idx = np.clip(np.searchsorted(freqs, new_freqs, side="right") - 1, 0, freqs.size - 2)
    inside = (new_freqs >= freqs[0]) & (new_freqs <= freqs[-1])
    runs = []
    cuts = np.flatnonzero(np.diff(idx) != 0) + 1
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, new_freqs.size]):
        sel = np.arange(lo, hi)[inside[lo:hi]]
        if sel.size:
            j = int(idx[lo])
            w = (new_freqs[sel] - freqs[j]) / (freqs[j + 1] - freqs[j])
            runs.append((int(sel[0]), int(sel[-1]) + 1, j, w))
    return runs


def _sorted(x: np.ndarray) -> bool:
    return bool(x.size < 2 or np.all(np.diff(x) >= 0))


def interpolate_lines(freqs: np.ndarray, values: np.ndarray, new_freqs: np.ndarray,
                      dtype: type = np.complex128) -> np.ndarray:
    """Linear interpolation of a complex per-line matrix (F, ...) onto ``new_freqs``; zero outside.

    Written interval by interval of the FRF lines straight into the result (of ``dtype``), so
    the only temporary is one interval's lines: Z of eq 2 on a record's lines costs its own
    size. ``new_freqs`` in any order (sorted ones take the fast path).
    """
    freqs = np.asarray(freqs, dtype=np.float64)
    new_freqs = np.asarray(new_freqs, dtype=np.float64)
    if not _sorted(new_freqs):
        order = np.argsort(new_freqs, kind="stable")
        out = np.empty((new_freqs.size,) + values.shape[1:], dtype=dtype)
        out[order] = interpolate_lines(freqs, values, new_freqs[order], dtype)
        return out
    out = np.zeros((new_freqs.size,) + values.shape[1:], dtype=dtype)
    if freqs.size == 1:
        out[new_freqs == freqs[0]] = values[0]
        return out
    for lo, hi, j, w in _interval_runs(freqs, new_freqs):
        w = w.reshape((-1,) + (1,) * (values.ndim - 1))
        out[lo:hi] = values[j] + w * (values[j + 1] - values[j])
    return out


def interpolated_matvec(freqs: np.ndarray, values: np.ndarray, new_freqs: np.ndarray,
                        vectors: np.ndarray) -> np.ndarray:
    """``out[l] = V(f_l) @ vectors[l]`` with V (F, N, M) linearly interpolated onto the sorted ``new_freqs``.

    Equal to ``line_matvec(interpolate_lines(freqs, values, new_freqs), vectors)`` without
    making the interpolated lines: per FRF interval p + w (q - p) with p = V_j x, q = V_{j+1} x
    (stacked matrix-vector products; GEMMs of a whole interval would start BLAS threads).
    Zero outside [freqs[0], freqs[-1]]. Used for the response predicted through G (eq 1).
    """
    freqs = np.asarray(freqs, dtype=np.float64)
    new_freqs = np.asarray(new_freqs, dtype=np.float64)
    if not _sorted(new_freqs):
        raise ValueError("interpolated_matvec: new_freqs must be ascending")
    out = np.zeros((new_freqs.size, values.shape[1]), dtype=np.result_type(values.dtype, vectors.dtype))
    for lo, hi, j, w in _interval_runs(freqs, new_freqs):
        # both neighbours at once, as stacked matrix-vector products (no BLAS threads for 24 x 24)
        pq = np.matmul(values[j:j + 2, None], vectors[None, lo:hi, :, None])[..., 0]     # (2, l, N)
        p = pq[0]
        p += w[:, None] * (pq[1] - p)
        out[lo:hi] = p
    return out
