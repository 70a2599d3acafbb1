"""The nonlinearity gate: from the first step's pair, whether the rig answers its target level nonlinearly.

The initial playout and the planned first step both drive along Z r (at 10 % and at full
level), so on a linear rig each band of the first step's response is a complex multiple of the
initial one's. :func:`nonlinearity_index` measures, per channel, the share of the first step's
response that is not (with the first step's shape correction as a second regressor, Z e_s
answering about e_s). The rig counts as nonlinear when some channel's index reaches
``threshold``: on the linear rigs of the zoo (also with a sharp mode, whose ringing makes window
ratios vary without any time variation) the index is at the noise (0.5-3 %), on every
suspension and vehicle rig 14-44 % in the worst channel. The shapers that need a nonlinear rig
(window, channel and band channel gains) read the verdict from the pair (``pair.notes["nonlinear"]``).
A campaign started from a given drive has no planned first step: it is never called nonlinear.

On a rig it calls nonlinear the gate also moves the second step's gains from the first pair's
chord to the tangent (:func:`chord_to_tangent`): the first pair's hindsight gains see the rig's
secant from 10 % to full level, the second step acts about full level, where a stiffening rig
answers more (on the envelope's hardening and bump rigs the second step's error fell by 13-50 %).
The scale per band is left on the pair (``pair.notes["tangent_scale"]``) for the step's gains.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ...stepgains import band_sums
from ..checks import check, finite, fraction_range
from ..context import CampaignContext
from ..pair import Pair
from ..state import CampaignState
from .base import Shaper, ShaperOptions


@dataclass(frozen=True)
class NonlinearityGateOptions(ShaperOptions):
    """The gate's options.

    Parameters
    ----------
    threshold : float
        The least index (0..1) in some response channel for the rig to count as nonlinear.
    tangent_range : tuple of float
        (lo, hi), 0 < lo <= 1 <= hi: the range of the chord-to-tangent scale of the second
        step's gains on a nonlinear rig (:func:`chord_to_tangent`); (1, 1) leaves them as measured.
        The default never raises a gain: on a softening rig the quadratic chord's tangent is an
        extrapolation that overshot (soft bushings: 6 playouts with hi 1.25 against 5).
    """

    threshold: float = 0.1
    tangent_range: tuple[float, float] = (0.5, 1.0)

    part = "nonlinearity-gate"
    requires = ("band-gains", "initial-estimate")

    def __post_init__(self) -> None:
        check(f"qnilc.{self.part}.threshold", finite(self.threshold) and 0 <= self.threshold <= 1, self.threshold)
        object.__setattr__(self, "tangent_range", fraction_range(f"qnilc.{self.part}.tangent_range",
                                                                 self.tangent_range, around_one=True))


@dataclass
class NonlinearityGateMemory:
    index: Optional[np.ndarray] = None          # per response channel, from the first step's pair


class NonlinearityGate(Shaper):
    """Measures the index on the first step's pair and tells later shapers the verdict."""

    Memory = NonlinearityGateMemory

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        mem = self.memory(state)
        if pair.planned and self.gains.lines > 0:
            mem.index = self._index(pair)
        pair.notes["nonlinear"] = mem.index is not None and float(np.max(mem.index)) >= self.opt.threshold
        if pair.planned and pair.notes["nonlinear"] and pair.played is not None and self.opt.tangent_range != (1.0, 1.0):
            assert self.gains.band_index is not None
            initial = pair.target_lines() - pair.error_lines()
            lo, hi = self.opt.tangent_range
            pair.notes["tangent_scale"] = chord_to_tangent(
                initial, initial + pair.change_lines(), self.gains.band_index, ctx.weights,
                np.abs(np.ravel(pair.played) + ctx.initial_level), ctx.initial_level, lo=lo, hi=hi)
        if mem.index is not None:
            pair.notes["nonlinearity_index"] = float(np.max(mem.index))

    def _index(self, pair: Pair) -> np.ndarray:
        """Y0 = R - E0 and Y1 = Y0 + DY on the bands' lines, from the pair's spectra, a channel at a time."""
        band = self.gains.band_index
        assert band is not None
        target, error, change = pair.target_lines(), pair.error_lines(), pair.change_lines()
        shape = pair.notes.get("shape_lines")
        index = np.zeros(change.shape[1])
        for c in range(change.shape[1]):
            initial = target[:, c] - error[:, c]
            dy = change[:, c]
            s = shape[:, c:c + 1] if shape is not None else None
            index[c] = nonlinearity_index(initial[:, None], (initial + dy)[:, None], band, s)[0]
        return index


def nonlinearity_index(initial_lines: np.ndarray, first_lines: np.ndarray, band_index: np.ndarray,
                       shape_lines: Optional[np.ndarray] = None) -> np.ndarray:
    """Per channel, the share of the first step's response that is not linear in the initial playout's.

    Both playouts drive along the same direction (u0 = level Z r, u1 = u0 + G_b Z r with one
    complex gain G_b per band b), so on a linear rig Y1 = c_b Y0 on every line of band b. The
    index is sqrt(sum_b min_c ||Y1 - c Y0||^2_b / sum_b ||Y1||^2_b) per channel (the least-squares
    complex c per channel and band): 0 for a linear, noise-free rig. With the first step's
    shape correction (``InitialShapeOptions.share``: u1 also holds a share of Z e_s) the least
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


def chord_to_tangent(initial_lines: np.ndarray, first_lines: np.ndarray, band_index: np.ndarray,
                     weights: np.ndarray, level: np.ndarray, initial_level: float, *,
                     lo: float, hi: float) -> np.ndarray:
    """Per gain band, the scale that moves a step's gain from the first pair's secant to the tangent.

    The initial playout drives at ``initial_level`` x Z r, the first step at ``level`` x Z r
    (per band), so per band the rig's chord gain from rest at the two levels is measured:
    c(x) = Re <Y, Y0> / <Y0, Y0> / (x / x0) relative to c(x0) = 1, pooled over the channels
    with the weights w_c^2. A symmetric stiffening (or softening) has a chord that grows with
    the square of the level to first order, c(x) = c0 + a x^2; its tangent at the level X is
    then t = c0 + 3 a X^2 = c(X) + 2 a X^2 (an identity of the quadratic chord), while the
    first pair's hindsight gain is the inverse of the secant s = (X c(X) - x0) / (X - x0)
    between the two playouts. The next step acts about X: its gain is scaled by s / t,
    clipped to [``lo``, ``hi``]; 1 on a linear rig (c(X) = 1) and where X <= x0.

    Parameters
    ----------
    initial_lines, first_lines : ndarray
        Y0 and Y1, the spectra (lines x channels) of the initial playout's and the first step's responses.
    band_index : ndarray
        The band of each line (-1: none), as the band gains use.
    weights : ndarray
        The channels' weights w_c.
    level : ndarray
        |alpha_b|, the first step's level along Z r per band (a scalar broadcasts).
    initial_level : float
        x0, the initial playout's level.
    lo, hi : float
        The range of the scale, 0 < lo <= 1 <= hi.

    Returns
    -------
    ndarray
        Bands, in [``lo``, ``hi``].
    """
    w2 = np.asarray(weights, dtype=np.float64) ** 2
    cross, power, _ = band_sums(first_lines, initial_lines, band_index)      # Re <Y1, Y0>_b, <Y0, Y0>_b
    cross, power = cross @ w2, power @ w2
    nb = cross.shape[0]
    x0 = float(initial_level)
    big = np.broadcast_to(np.asarray(level, dtype=np.float64), (nb,))
    scale = np.ones(nb)
    ok = (power > 0) & (big > x0 * (1.0 + 1e-9)) & (x0 > 0)
    if not np.any(ok):
        return scale
    chord = np.where(ok, cross / np.where(power > 0, power, 1.0) * x0 / np.where(ok, big, 1.0), 1.0)
    quad = (chord - 1.0) / np.where(ok, big ** 2 - x0 ** 2, 1.0)
    secant = (big * chord - x0) / np.where(ok, big - x0, 1.0)
    tangent = chord + 2.0 * quad * big ** 2
    good = ok & (secant > 0) & (tangent > 0)
    scale[good] = np.clip(secant[good] / tangent[good], lo, hi)
    return scale
