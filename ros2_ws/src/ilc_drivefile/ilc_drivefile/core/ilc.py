"""ILC updates on whole records: classical offline ILC and the QNILC pieces (paper III-IV).

Signals are real time histories (samples x channels). Per-line matrices (impedance,
FRF) are given on the record's own FFT lines, ``numpy.fft.rfftfreq(num_samples, dt)``:
shape (L, N, M) for an impedance mapping M response channels to N drive channels.
"""
from __future__ import annotations

from typing import Callable, Optional, Protocol

import numpy as np

from .spectra import GROUP, MEMO, filter_by_lines, inband_spectrum, record_from_lines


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
    spec = inband_spectrum(x, lines.shape[0], dtype=_work_dtype(lines))
    if band_scale is not None:
        scale_bands(spec, *band_scale)
    return record_from_lines(line_matvec(lines, spec), x.shape[0])


def scale_bands(spectrum: np.ndarray, band_index: np.ndarray, scale: np.ndarray) -> None:
    """``spectrum`` (lines x channels) times ``scale[b]`` (per channel) on the lines of band b, in place.

    The bands of :func:`band_lines` are contiguous, ascending line ranges.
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


GAIN_MODES = ("global", "band", "channel")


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


def gains_from_pair(error: np.ndarray, increment: np.ndarray, played_gain: np.ndarray, weights: np.ndarray, *,
                    mode: str, band_index: np.ndarray | None = None, complex_gain: bool = False,
                    return_coherence: bool = False, error_lines: Optional[list] = None,
                    band_channel_sums: Optional[list] = None) -> "np.ndarray | tuple[np.ndarray, np.ndarray]":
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
    exact for a linear rig whose model is wrong by a gain and a phase per band;
    ``return_coherence`` (complex gains only) also returns each band's squared coherence rho_b
    (:func:`_complex_gains`), how much of the band's error the played pair explains.
    ``error_lines`` (complex gains): a list that receives the error's spectrum on the bands'
    lines, one array per channel group in channel order (for a caller that needs it next,
    :mod:`.campaign.contact`, without transforming the error again).
    ``band_channel_sums`` (mode ``band``): a list that receives, unweighted, per band and response
    channel, Re <E, DY>, <DY, DY> and <E, E> (three arrays bands x channels, as
    :func:`band_sums` of the same spectra), taken from the spectra the
    gains are measured on (for :mod:`.campaign.errorscale`'s band channel gains).
    """
    if complex_gain:
        return _complex_gains(error, increment, played_gain, weights, mode=mode, band_index=band_index,
                              return_coherence=return_coherence, error_lines=error_lines,
                              band_channel_sums=band_channel_sums)
    if return_coherence:
        raise ValueError("return_coherence needs complex_gain")
    if isinstance(error, TrackingError):
        error = np.asarray(error)
    w = np.asarray(weights, dtype=np.float64)
    played = np.asarray(played_gain, dtype=np.float64).reshape(-1)
    glob = optimal_gain(error, increment, float(played[0]), w)
    if mode == "global":
        return np.array([glob])
    if mode == "channel":
        num = np.einsum("ij,ij->j", increment, error)
        den = np.einsum("ij,ij->j", increment, increment)
        p = np.broadcast_to(played, (error.shape[1],))
        ok = den > 1e-12 * max(den.max(), 1e-300)
        return np.where(ok, p * num / np.where(ok, den, 1.0), glob)
    if mode == "band":
        if band_index is None:
            raise ValueError("band mode needs band_index")
        num, den, _, tot, _ = _band_sums(increment, error, w, band_index, band_channel_sums=band_channel_sums)
        num = num.real
        p = np.broadcast_to(played, (den.size,))
        ok = den > 1e-6 * tot
        return np.where(ok, p * num / np.where(ok, den, 1.0), glob)
    raise ValueError(f"unknown gain mode {mode!r}; choose one of {', '.join(GAIN_MODES)}")


def _line_sums(increment: np.ndarray, error: np.ndarray, weights: np.ndarray, lines: Optional[int] = None,
               error_lines: Optional[list] = None,
               on_group: Optional[Callable[[slice, np.ndarray, np.ndarray], None]] = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Per FFT line l < ``lines``: sum_c w_c^2 conj(dE_c) E_c (complex), sum_c w_c^2 |dE_c|^2 and
    sum_c w_c^2 |E_c|^2, and the second summed over every line of the record (the bands'
    energy reference).

    Spectra on the first ``lines`` lines only (default all; :func:`.spectra.inband_spectrum`);
    the sum over all lines comes from the samples by Parseval (one-sided: (n sum x^2 + |X_0|^2
    + |X_n/2|^2) / 2 per channel). ``error_lines``: receives the error's lines per channel group;
    ``on_group(columns, error_lines, change_lines)`` is called with each group's spectra.
    """
    n = increment.shape[0]
    lines = n // 2 + 1 if lines is None else int(lines)
    w2 = np.asarray(weights, dtype=np.float64) ** 2
    de = inband_spectrum(increment, lines, memo=MEMO)        # Broyden's dy next (eq 19)
    lazy = isinstance(error, TrackingError)
    known = None if lazy else MEMO.get(error, lines)         # the target's, when it is the error
    num = np.zeros(lines, dtype=np.complex128)
    den = np.zeros(lines)
    eng = np.zeros(lines)
    for c in range(0, error.shape[1], GROUP):
        g = slice(c, c + GROUP)
        if known is not None:
            ee = known[:lines, g]
        else:
            ee = np.fft.rfft(error.columns(g) if lazy else error[:, g], axis=0)[:lines]
        if error_lines is not None:
            error_lines.append(ee.copy())          # not a view that would keep the whole rfft alive
        d = de[:, g]
        if on_group is not None:
            on_group(g, ee, d)
        num += (d.conj() * ee) @ w2[g]
        den += (d.real ** 2 + d.imag ** 2) @ w2[g]
        eng += (ee.real ** 2 + ee.imag ** 2) @ w2[g]
    nyq = (increment[0::2].sum(axis=0) - increment[1::2].sum(axis=0)) ** 2 if n % 2 == 0 else 0.0
    per_channel = 0.5 * (n * np.einsum("ij,ij->j", increment, increment) + increment.sum(axis=0) ** 2 + nyq)
    return num, den, eng, float(per_channel @ w2)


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


def _band_sums(increment: np.ndarray, error: "np.ndarray | TrackingError", weights: np.ndarray,
               band_index: np.ndarray, error_lines: Optional[list] = None,
               band_channel_sums: Optional[list] = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, complex]:
    """Per band b: sum over its lines of :func:`_line_sums`' complex numerator, its
    denominator and the error energy; the all-lines energy reference; and the global complex
    gain over every band's lines (what a band without energy falls back to).
    ``band_channel_sums``: see :func:`gains_from_pair`."""
    used = np.flatnonzero(band_index >= 0)
    lines = int(used[-1]) + 1 if used.size else 0
    bi = band_index[:lines]
    sel = bi >= 0
    nb = int(band_index.max()) + 1
    on_group = None
    if band_channel_sums is not None:
        per_channel = [np.zeros((nb, increment.shape[1])) for _ in range(3)]

        def on_group(g: slice, ee: np.ndarray, d: np.ndarray) -> None:
            for acc, part in zip(per_channel, band_sums(ee, d, bi)):
                acc[:, g] = part
    num_l, den_l, eng_l, tot = _line_sums(increment, error, weights, lines, error_lines, on_group)
    if band_channel_sums is not None:
        band_channel_sums.extend(per_channel)
    glob_den = float(den_l[sel].sum())
    glob = complex(num_l[sel].sum()) / glob_den if glob_den > 0 else 0.0
    den = np.bincount(bi[sel], weights=den_l[sel], minlength=nb)
    eng = np.bincount(bi[sel], weights=eng_l[sel], minlength=nb)
    num = (np.bincount(bi[sel], weights=num_l[sel].real, minlength=nb)
           + 1j * np.bincount(bi[sel], weights=num_l[sel].imag, minlength=nb))
    return num, den, eng, tot, glob


def _complex_gains(error: np.ndarray, increment: np.ndarray, played_gain: np.ndarray, weights: np.ndarray, *,
                   mode: str, band_index: np.ndarray | None, return_coherence: bool = False,
                   error_lines: Optional[list] = None,
                   band_channel_sums: Optional[list] = None) -> "np.ndarray | tuple[np.ndarray, np.ndarray]":
    """Complex gains per band (one band for ``global``): the complex line search of eq 20-21.

    Per-line sums on the bands' lines only (:func:`_line_sums`), gathered by ``bincount``.
    With ``return_coherence`` also rho_b = |<DY, E>_b|^2 / (<DY, DY>_b <E, E>_b) in [0, 1]:
    the fraction of the band's error energy that the best gain along the step removes (the
    squared coherence of the response change with the error; 0 for a band without energy).
    """
    w = np.asarray(weights, dtype=np.float64)
    total_lines = increment.shape[0] // 2 + 1
    if mode == "global":
        band_index = np.zeros(total_lines, dtype=np.int64)
    elif mode != "band" or band_index is None:
        raise ValueError("complex gains need mode 'global' or 'band' (with band_index)")
    num, den, eng, tot, glob = _band_sums(increment, error, w, band_index, error_lines,
                                          band_channel_sums if mode == "band" else None)
    played = np.broadcast_to(np.asarray(played_gain).reshape(-1), (den.size,))
    ok = den > 1e-6 * tot
    gains = played * np.where(ok, num / np.where(ok, den, 1.0), glob)
    if not return_coherence:
        return gains
    prod = den * eng
    coherence = np.where(ok & (prod > 0), np.abs(num) ** 2 / np.where(prod > 0, prod, 1.0), 0.0)
    return gains, np.clip(coherence, 0.0, 1.0)


def trusted_gains(gains: np.ndarray, trust: float, max_ratio: float = np.inf) -> np.ndarray:
    """Gains shrunk towards the model's gain 1 in log space: alpha^t (|alpha|^t at t arg alpha).

    Used for the first step's gain from the initial playout (``QnilcOptions.initial_trust``):
    a pair measured below the target level, as the identification is.

    ``trust`` 1 returns the gains, 0 ones, 0.5 the geometric mean of the two. Only gains that
    step forwards (positive, or a positive real part) are shrunk; the others are returned as
    they are, so a measured "no descent" is never turned into a step. ``max_ratio`` bounds
    |shrunk| / |alpha|: the response the pair predicts for the shrunk gain is at most that
    many times the target (a rig that answers the 10 % playout far more than the model says
    is not driven far above its target on the first step).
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


def apply_gains(direction: np.ndarray, gains: np.ndarray, *, mode: str,
                band_index: np.ndarray | None = None) -> np.ndarray:
    """The drive step alpha * d for the gains of :func:`gains_from_pair` (eq 14 with alpha per mode).

    Complex gains multiply the step's positive FFT lines (a gain and a phase per band).
    """
    if mode in ("global", "channel") and not np.iscomplexobj(gains):
        if mode == "global":
            return float(gains[0]) * direction
        return direction * gains[None, :direction.shape[1]]
    if mode in ("global", "band"):
        lines = direction.shape[0] // 2 + 1
        if mode == "global":
            scale = np.full(lines, complex(gains[0]))
        else:
            if band_index is None:
                raise ValueError("band mode needs band_index")
            scale = np.where(band_index >= 0, gains[np.clip(band_index, 0, None)], 0.0)
        return filter_by_lines(direction, scale)
    raise ValueError(f"unknown gain mode {mode!r}")


def band_lines(num_samples: int, sample_rate: float, edges: list[float]) -> np.ndarray:
    """Band index of every FFT line of a record for band ``edges`` (Hz, ascending); -1 above the last."""
    f = np.fft.rfftfreq(num_samples, 1.0 / sample_rate)
    idx = np.searchsorted(np.asarray(edges[1:-1]), f, side="right")
    idx[f > edges[-1]] = -1
    return idx
