"""Step gains from one played pair and the step they scale (paper eqs 20-21 and 26, generalised).

What a QNILC step's gain is measured on (the response change a played step caused, and the
error it was made from) and how it is played: :func:`gains_from_pair` (one gain, one per
frequency band or per channel; real or complex), the per-line and per-band sums behind it
(:func:`band_sums` is also what the band channel gains use), :func:`trusted_gains` (the first
step's shrink towards the model), :func:`apply_gains` and :func:`band_lines` (the FFT lines of
each gain band). Records are samples x channels, spectra ``rfft`` lines x channels.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from .ilc import TrackingError, optimal_gain
from .spectra import GROUP, MEMO, filter_by_lines, inband_spectrum, line_power

GAIN_MODES = ("global", "band", "channel")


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
    return num, den, eng, float(line_power(increment) @ w2)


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
    per_channel = [np.zeros((nb, increment.shape[1])) for _ in range(3)] if band_channel_sums is not None else []

    def add_group(g: slice, ee: np.ndarray, d: np.ndarray) -> None:
        for acc, part in zip(per_channel, band_sums(ee, d, bi)):
            acc[:, g] = part
    on_group = add_group if band_channel_sums is not None else None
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
