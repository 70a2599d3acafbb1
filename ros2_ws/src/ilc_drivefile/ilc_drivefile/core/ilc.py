"""ILC updates on whole records: classical offline ILC and the QNILC pieces (paper III-IV).

Signals are real time histories (samples x channels). Per-line matrices (impedance,
FRF) are given on the record's own FFT lines, ``numpy.fft.rfftfreq(num_samples, dt)``:
shape (L, N, M) for an impedance mapping M response channels to N drive channels.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np


class RecordOperator(Protocol):
    """A per-line operator applied to whole records, e.g. :class:`~ilc_drivefile.core.impedance.Impedance`."""

    def apply(self, x: np.ndarray) -> np.ndarray: ...


def apply_lines(lines: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Filter the record ``x`` (samples x M) by the per-line matrix ``lines`` (L, N, M).

    y = IFFT(H(f) X(f)), the product taken on each FFT line; this treats the record as
    periodic, which is why targets and drives carry ramps at both ends. ``lines`` may cover
    only the first L of the record's lines (the rest are zero).
    """
    n = x.shape[0]
    spec = np.fft.rfft(x, axis=0)                       # (L_record, M)
    if lines.shape[0] > spec.shape[0]:
        raise ValueError(f"{lines.shape[0]} lines for a record with {spec.shape[0]} FFT lines")
    out = np.zeros((spec.shape[0], lines.shape[1]), dtype=np.result_type(lines.dtype, spec.dtype))
    out[:lines.shape[0]] = line_matvec(lines, spec[:lines.shape[0]])
    return np.fft.irfft(out, n=n, axis=0)


def line_matvec(lines: np.ndarray, vectors: np.ndarray, block: int = 16384) -> np.ndarray:
    """``out[l] = lines[l] @ vectors[l]`` for every line: (L, N, M) x (L, M) -> (L, N).

    Computed in blocks of lines so the temporaries stay small for long records.
    """
    out = np.empty((lines.shape[0], lines.shape[1]), dtype=np.result_type(lines.dtype, vectors.dtype))
    for a in range(0, lines.shape[0], block):
        b = min(a + block, lines.shape[0])
        out[a:b] = np.matmul(lines[a:b], vectors[a:b, :, None])[..., 0]
    return out


def search_direction(impedance: "np.ndarray | RecordOperator", error: np.ndarray) -> np.ndarray:
    """Search direction d_k = Z_k e_k (paper eqs 13-14; the classical correction of eq 3).

    ``impedance`` is an :class:`~ilc_drivefile.core.impedance.Impedance` (any
    :class:`RecordOperator`) or per-line matrices
    (L, N, M) on the record's first L FFT lines.
    """
    if isinstance(impedance, np.ndarray):
        return apply_lines(impedance, error)
    return impedance.apply(error)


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
    """<a, b> = sum over samples and channels of w_c^2 a b (real signals; Parseval of eq 10's norm)."""
    w2 = np.asarray(weights, dtype=np.float64) ** 2
    return float(np.sum(a * b * w2[None, :]))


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
    mask = broyden_lines(out, np.fft.rfft(drive_step, axis=0)[:out.shape[0]],
                         np.fft.rfft(response_step, axis=0)[:out.shape[0]], min_relative_energy=min_relative_energy,
                         min_cosine=min_cosine, max_relative_correction=max_relative_correction)
    return out, mask


def broyden_lines(lines: np.ndarray, s: np.ndarray, dy: np.ndarray, *, min_relative_energy: float = 1e-4,
                  min_cosine: float = 1e-3, max_relative_correction: float = np.inf,
                  block: int = 16384) -> np.ndarray:
    """Eq 19 in place on per-line matrices ``lines`` (L, N, M), given the spectra s (L, N), dy (L, M).

    Lines are skipped (left unchanged) where they carry little energy (|s|^2 below
    ``min_relative_energy`` times the largest active line's), where the denominator is
    small (|s^H Z dy| < ``min_cosine`` |s| |Z dy|), where Z is zero (outside the control
    band) and where the measured secant disagrees with the model by more than
    ``max_relative_correction`` (|s - Z dy| > that times |s|: more likely noise or a
    nonlinear product from other lines than a model error). The denominator is s^H Z dy:
    the printed <Z dy, s> is its complex conjugate, and only s^H Z dy makes the secant
    condition Z_{k+1} dy = s hold. Works in blocks of lines (no full copy). Returns the mask
    of updated lines.
    """
    n_lines = lines.shape[0]
    s_norm2 = np.sum(np.abs(s) ** 2, axis=1)
    active = np.empty(n_lines, dtype=bool)
    for a in range(0, n_lines, block):
        active[a:a + block] = np.any(lines[a:a + block] != 0, axis=(1, 2))
    floor = min_relative_energy * (s_norm2[active].max() if active.any() else 0.0)
    mask = np.zeros(n_lines, dtype=bool)
    for a in range(0, n_lines, block):
        b = min(a + block, n_lines)
        z = lines[a:b]
        sb = s[a:b]
        zdy = np.matmul(z, dy[a:b, :, None])[..., 0]                   # Z dy, (l, N)
        den = np.sum(sb.conj() * zdy, axis=1)                          # s^H Z dy
        zdy_norm = np.sqrt(np.sum(np.abs(zdy) ** 2, axis=1))
        corr = np.sqrt(np.sum(np.abs(sb - zdy) ** 2, axis=1))
        sn = np.sqrt(s_norm2[a:b])
        m = (active[a:b] & (s_norm2[a:b] > floor) & (np.abs(den) > min_cosine * sn * zdy_norm)
             & (corr <= max_relative_correction * sn) & (np.abs(den) > 0))
        mask[a:b] = m
        if m.any():
            idx = np.flatnonzero(m)
            zm = z[idx]
            sh_z = np.matmul(sb[idx].conj()[:, None, :], zm)[:, 0, :]    # s^H Z, (l, M)
            # (I + (s - Z dy) s^H / den) Z  ==  Z + outer(s - Z dy, s^H Z) / den
            z[idx] = zm + ((sb[idx] - zdy[idx])[:, :, None] * sh_z[:, None, :]) / den[idx][:, None, None]
    return mask


GAIN_MODES = ("global", "band", "channel")


def gains_from_pair(error: np.ndarray, increment: np.ndarray, played_gain: np.ndarray, weights: np.ndarray, *,
                    mode: str, band_index: np.ndarray | None = None, complex_gain: bool = False) -> np.ndarray:
    """Optimal gains along a direction from one measured pair (eq 26, generalised).

    ``increment`` is the response change caused by the drive change ``played_gain`` * d
    (the estimating step lambda d of eq 22, or an iteration step played with gain alpha);
    the gain minimising ||e_k - (alpha/played) increment||^2 is
    alpha = played <increment, e_k> / <increment, increment>. ``mode``:

    - ``global``: one gain (the paper), returns shape (1,);
    - ``band``: one gain per frequency band; ``band_index[l]`` names the band of FFT line l
      (-1 = no band). Exact for a linear rig, whose bands do not interact. Shape (B,);
    - ``channel``: one gain per response channel, applied to the drive channel of the same
      index (square, diagonally dominant rigs). Shape (M,).
    Lines or channels without energy get the global gain. Gains are not clipped here.

    ``complex_gain`` (modes ``global`` and ``band``): the gain is the complex minimiser of eq 20
    (the paper takes alpha in C), alpha = played <DY, E> / <DY, DY> over the band's positive
    FFT lines with the complex inner product: it scales and rotates the step's phase per band,
    exact for a linear rig whose model is wrong by a gain and a phase per band.
    """
    if complex_gain:
        return _complex_gains(error, increment, played_gain, weights, mode=mode, band_index=band_index)
    w = np.asarray(weights, dtype=np.float64)
    played = np.asarray(played_gain, dtype=np.float64).reshape(-1)
    glob = optimal_gain(error, increment, float(played[0]), w)
    if mode == "global":
        return np.array([glob])
    if mode == "channel":
        num = np.sum(increment * error, axis=0)
        den = np.sum(increment * increment, axis=0)
        p = np.broadcast_to(played, (error.shape[1],))
        ok = den > 1e-12 * max(den.max(), 1e-300)
        return np.where(ok, p * num / np.where(ok, den, 1.0), glob)
    if mode == "band":
        if band_index is None:
            raise ValueError("band mode needs band_index")
        de = np.fft.rfft(increment, axis=0) * w[None, :]
        ee = np.fft.rfft(error, axis=0) * w[None, :]
        nb = int(band_index.max()) + 1
        out = np.empty(nb)
        p = np.broadcast_to(played, (nb,))
        tot = np.sum(np.abs(de) ** 2)
        for b in range(nb):
            sel = band_index == b
            den = np.sum(np.abs(de[sel]) ** 2)
            num = np.sum((de[sel].conj() * ee[sel]).real)
            out[b] = p[b] * num / den if den > 1e-6 * tot else glob
        return out
    raise ValueError(f"unknown gain mode {mode!r}; choose one of {', '.join(GAIN_MODES)}")


def _complex_gains(error: np.ndarray, increment: np.ndarray, played_gain: np.ndarray, weights: np.ndarray, *,
                   mode: str, band_index: np.ndarray | None) -> np.ndarray:
    """Complex gains per band (one band for ``global``): the complex line search of eq 20-21."""
    w = np.asarray(weights, dtype=np.float64)
    de = np.fft.rfft(increment, axis=0) * w[None, :]
    ee = np.fft.rfft(error, axis=0) * w[None, :]
    if mode == "global":
        band_index = np.zeros(de.shape[0], dtype=np.int64)
    elif mode != "band" or band_index is None:
        raise ValueError("complex gains need mode 'global' or 'band' (with band_index)")
    nb = int(band_index.max()) + 1
    played = np.broadcast_to(np.asarray(played_gain).reshape(-1), (nb,))
    tot = float(np.sum(np.abs(de) ** 2))
    glob_den = float(np.sum(np.abs(de[band_index >= 0]) ** 2))
    glob = complex(np.sum(de[band_index >= 0].conj() * ee[band_index >= 0])) / glob_den if glob_den > 0 else 0.0
    out = np.empty(nb, dtype=np.complex128)
    for b in range(nb):
        sel = band_index == b
        den = float(np.sum(np.abs(de[sel]) ** 2))
        num = complex(np.sum(de[sel].conj() * ee[sel]))
        out[b] = played[b] * (num / den if den > 1e-6 * tot else glob)
    return out


def apply_gains(direction: np.ndarray, gains: np.ndarray, *, mode: str,
                band_index: np.ndarray | None = None) -> np.ndarray:
    """The drive step alpha * d for the gains of :func:`gains_from_pair` (eq 14 with alpha per mode).

    Complex gains multiply the step's positive FFT lines (a gain and a phase per band).
    """
    if np.iscomplexobj(gains) and mode in ("global", "band"):
        spec = np.fft.rfft(direction, axis=0)
        if mode == "global":
            scale = np.full(spec.shape[0], complex(gains[0]))
        else:
            if band_index is None:
                raise ValueError("band mode needs band_index")
            scale = np.where(band_index >= 0, gains[np.clip(band_index, 0, None)], 0.0)
        return np.fft.irfft(spec * scale[:, None], n=direction.shape[0], axis=0)
    if mode == "global":
        return float(gains[0]) * direction
    if mode == "channel":
        return direction * gains[None, :direction.shape[1]]
    if mode == "band":
        if band_index is None:
            raise ValueError("band mode needs band_index")
        spec = np.fft.rfft(direction, axis=0)
        scale = np.where(band_index >= 0, gains[np.clip(band_index, 0, None)], 0.0)
        return np.fft.irfft(spec * scale[:, None], n=direction.shape[0], axis=0)
    raise ValueError(f"unknown gain mode {mode!r}")


def band_lines(num_samples: int, sample_rate: float, edges: list[float]) -> np.ndarray:
    """Band index of every FFT line of a record for band ``edges`` (Hz, ascending); -1 above the last."""
    f = np.fft.rfftfreq(num_samples, 1.0 / sample_rate)
    idx = np.searchsorted(np.asarray(edges[1:-1]), f, side="right")
    idx[f > edges[-1]] = -1
    return idx
