"""Window gains: where along the record the last step overshot or fell short, on a nonlinear rig.

On a rig that is not linear at target level (a progressive bumper, snubbing bushings, a
saturating valve, friction, the corners of a vehicle) the rig's answer to a small drive change
depends on where along the record it is played: the linearisation about the road trajectory
is time-varying. The step Z e, with one complex gain per band, treats the record as time
invariant, and what is left after a step is largely that time variation: measured on the
corner, a real gain per channel and 0.5 s window chosen in hindsight on a played pair leaves
20-30 % less of the vertical error than the band gains did (docs/convergence.md, "Window
gains"). This module measures, on one accepted pair, each window's hindsight gain relative to
its channel's, beta_w / beta_c with beta = <e, dy> / <dy, dy>, and returns it (clipped, and
shrunk towards 1 where the window's response change is small) as the factor by which the next
step's error is scaled there before Z — a window where the step overshot is asked for less,
one where it fell short for more.

The band gains pool every response channel, so a channel that wanted a different step from the
others gets their compromise (on a corner on its bump stop the vertical channel, which carries
most of the energy, sets the pooled gain, and the horizontal ones wanted more or less):
:func:`channel_gains` scales the window gains of each channel by its own hindsight gain relative
to the pooled one, where the step moved it along its error and the previous pair's ratio was on
the same side of 1 (zoo, variants, random rigs and roads, 241 cases: 14 fewer playouts, 1 more;
docs/convergence.md, item 8 of "The default method").

Only on a rig shown to be nonlinear: :func:`nonlinearity_index` compares the first step's
response with the initial playout's (both along Z r, at 10 % and at full level; a linear rig
answers each band with a complex multiple of the initial response). On the linear rigs (also
with a sharp mode, whose ringing makes window ratios vary without any time variation) the
index is at the noise (0.5-3 %) and no window gain is used; on every suspension and vehicle
rig of the zoo it is 14-44 % in the worst channel.

Axis convention: records are samples x channels; window sums are windows x channels.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..stepgains import band_sums
from .contact import window_sums as contact_window_sums

__all__ = ["nonlinearity_index", "window_sums", "window_gains", "channel_gains", "band_sums"]


def nonlinearity_index(initial_lines: np.ndarray, first_lines: np.ndarray, band_index: np.ndarray,
                       shape_lines: Optional[np.ndarray] = None) -> np.ndarray:
    """Per channel, the share of the first step's response that is not linear in the initial playout's.

    Both playouts drive along the same direction (u0 = level Z r, u1 = u0 + G_b Z r with one
    complex gain G_b per band b), so on a linear rig Y1 = c_b Y0 on every line of band b. The
    index is sqrt(sum_b min_c ||Y1 - c Y0||^2_b / sum_b ||Y1||^2_b) per channel (the least-squares
    complex c per channel and band): 0 for a linear, noise-free rig. With the first step's
    shape correction (``QnilcOptions.initial_shape``: u1 also holds a share of Z e_s) the least
    squares take E_s as a second regressor, Y1 ~ c Y0 + c' E_s per channel and band (Z e_s
    answers about e_s, as modelled).

    Parameters
    ----------
    initial_lines, first_lines : ndarray
        Y0 and Y1, the spectra (``rfft`` lines x channels) of the initial playout's and the
        first step's responses on at least the bands' lines.
    band_index : ndarray
        The band of each of those lines (-1: none), as the band gains use
        (:func:`~ilc_drivefile.core.stepgains.band_lines`); longer than the spectra is allowed.
    shape_lines : ndarray, optional
        E_s on the same lines (lines x channels), when the first step held a shape correction.

    Returns
    -------
    ndarray
        Channels, in [0, 1].
    """
    lines = min(initial_lines.shape[0], first_lines.shape[0], np.asarray(band_index).shape[0])
    if shape_lines is not None:
        lines = min(lines, shape_lines.shape[0])
    bands = np.asarray(band_index)[:lines]
    y0, y1 = initial_lines[:lines], first_lines[:lines]
    residual = np.zeros(y1.shape[1])
    total = np.zeros(y1.shape[1])
    for b in range(int(bands.max(initial=-1)) + 1):
        sel = bands == b
        power1 = np.einsum("lc,lc->c", y1[sel].conj(), y1[sel]).real
        total += power1
        cross = np.einsum("lc,lc->c", y0[sel].conj(), y1[sel])
        power0 = np.einsum("lc,lc->c", y0[sel].conj(), y0[sel]).real
        explained = np.where(power0 > 0, np.abs(cross) ** 2 / np.where(power0 > 0, power0, 1.0), 0.0)
        if shape_lines is not None:               # two regressors: the normal equations' 2 x 2 Gram matrix
            es = shape_lines[:lines][sel]
            g01 = np.einsum("lc,lc->c", y0[sel].conj(), es)
            g11 = np.einsum("lc,lc->c", es.conj(), es).real
            h1 = np.einsum("lc,lc->c", es.conj(), y1[sel])
            det = power0 * g11 - np.abs(g01) ** 2
            ok = det > 1e-12 * np.maximum(power0 * g11, 1e-300)
            safe = np.where(ok, det, 1.0)
            # h^H G^-1 h with G = [[p0, g01], [conj g01, g11]], h = [cross, h1]
            both = (g11 * np.abs(cross) ** 2 + power0 * np.abs(h1) ** 2
                    - 2.0 * np.real(np.conj(cross) * g01 * h1)) / safe
            alone = np.where(g11 > 0, np.abs(h1) ** 2 / np.where(g11 > 0, g11, 1.0), 0.0)
            explained = np.where(ok, both, np.maximum(explained, alone))
        residual += power1 - explained
    return np.where(total > 0, np.sqrt(np.maximum(residual, 0.0) / np.where(total > 0, total, 1.0)), 0.0)


def window_sums(error: np.ndarray, response_change: np.ndarray,
                window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per window and channel: <e, dy>, <dy, dy> and <e, e> over whole windows (a last partial
    window is left out; :func:`.contact.window_sums` with e as the second record).

    Parameters
    ----------
    error : ndarray
        e = r - y_k on the played record, samples x channels.
    response_change : ndarray
        dy = y_{k+1} - y_k, same shape.
    window : int
        Samples per window.

    Returns
    -------
    cross, change, error_power : ndarray
        Each windows x channels.
    """
    cross, error_power, change = contact_window_sums(response_change, error, window)
    return cross, change, error_power


def window_gains(cross: np.ndarray, change: np.ndarray, *, lo: float = 0.5, hi: float = 2.0) -> np.ndarray:
    """The next step's error scale per window and channel: the window's hindsight gain relative to its channel's.

    With beta_w = <e, dy>_w / <dy, dy>_w (the best real gain of the played change in window w)
    and beta_c the same over the channel's whole record, the scale is
    (beta_w / beta_c clipped to [``lo``, ``hi``]) ** s_w, s_w = <dy, dy>_w / (<dy, dy>_w +
    mean_w <dy, dy>_w): a window with little response change (whose ratio is mostly noise)
    stays near 1. A channel with beta_c <= 0 (the step did not descend in it) keeps 1.

    Parameters
    ----------
    cross, change : ndarray
        :func:`window_sums`, windows x channels.
    lo, hi : float
        The range of the ratio, 0 < lo <= 1 <= hi.

    Returns
    -------
    ndarray
        Windows x channels, in [``lo``, ``hi``].
    """
    cross = np.asarray(cross, dtype=np.float64)
    change = np.asarray(change, dtype=np.float64)
    scale = np.ones_like(cross)
    if cross.shape[0] == 0:
        return scale
    total = change.sum(axis=0)
    beta_c = np.where(total > 0, cross.sum(axis=0) / np.where(total > 0, total, 1.0), 0.0)
    live = (change > 0) & (beta_c[None, :] > 0)
    ratio = np.where(live, cross / np.where(live, change * beta_c[None, :], 1.0), 1.0)
    weight = change / (change + change.mean(axis=0, keepdims=True) + 1e-300)
    scale[live] = np.exp(weight[live] * np.log(np.clip(ratio[live], lo, hi)))
    return scale


def channel_gains(cross: np.ndarray, change: np.ndarray, error_power: np.ndarray, weights: np.ndarray,
                  previous: "np.ndarray | None" = None, *, lo: float = 0.5, hi: float = 2.0,
                  min_coherence: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The next step's error scale per response channel: its hindsight gain relative to the pooled one.

    The band gains (eq 26 per band) pool every response channel, weighted by w_c^2, so a
    channel that wanted a smaller or larger step than the others gets the compromise (on a
    hardening corner the vertical channel sets the pooled gain; the horizontal ones wanted
    5-10 % more or less, on the same side pair after pair). With
    beta_c = <e_c, dy_c> / <dy_c, dy_c> and the pooled real gain beta = sum_c w_c^2 <e_c, dy_c> /
    sum_c w_c^2 <dy_c, dy_c>, the channel's ratio is beta_c / beta clipped to [``lo``, ``hi``],
    where the step moved the channel along its error (squared coherence <e, dy>^2 / (<e, e>
    <dy, dy>) at least ``min_coherence``), else 1. A ratio is used only where it is the first
    pair's (``previous`` None) or on the same side of 1 as the previous pair's: a channel whose
    ratio flips from pair to pair (on the full vehicle, where a channel's response change is
    much of it its neighbours' coupling) keeps 1.

    The same per frequency band: sums ``(bands, M)`` (the real part of the band's complex
    inner products), pooled per band; every leading axis is such a group.

    Parameters
    ----------
    cross, change, error_power : ndarray
        Per channel (last axis) over the record, or per band and channel: <e, dy>, <dy, dy>
        and <e, e> (e = r - y_k, dy = y_{k+1} - y_k).
    weights : ndarray
        The channels' weights w_c, as the band gains use them.
    previous : ndarray or None
        The ratio the previous accepted pair returned (None for the first pair: its ratio is
        used as it is; ones: none of it is).
    lo, hi : float
        The range of the ratio, 0 < lo <= 1 <= hi.
    min_coherence : float
        The least squared coherence of a channel whose ratio is used.

    Returns
    -------
    scale, ratio : ndarray
        The shape of ``cross``: the scale for the next step's error, and the ratio to pass as
        ``previous`` with the next pair.
    """
    cross = np.asarray(cross, dtype=np.float64)
    change = np.asarray(change, dtype=np.float64)
    error_power = np.asarray(error_power, dtype=np.float64)
    w2 = np.asarray(weights, dtype=np.float64) ** 2
    pooled_den = change @ w2
    pooled = np.where(pooled_den > 0, (cross @ w2) / np.where(pooled_den > 0, pooled_den, 1.0), 0.0)
    pooled = np.asarray(pooled)[..., None]
    ratio = np.ones_like(cross)
    prod = change * error_power
    coherent = (cross > 0) & (prod > 0) & (pooled > 0)
    coherence = np.where(coherent, cross ** 2 / np.where(prod > 0, prod, 1.0), 0.0)
    live = coherent & (coherence >= min_coherence)
    ratio[live] = np.clip((cross / np.where(live, change * pooled, 1.0))[live], lo, hi)
    if previous is None:
        return ratio.copy(), ratio
    previous = np.asarray(previous, dtype=np.float64)
    if previous.shape != ratio.shape:
        return np.ones_like(ratio), ratio
    agree = (ratio - 1.0) * (previous - 1.0) > 0
    return np.where(agree, ratio, 1.0), ratio
