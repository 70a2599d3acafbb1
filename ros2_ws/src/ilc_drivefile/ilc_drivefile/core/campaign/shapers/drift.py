"""Drift: a rig whose gain changes from playout to playout (oil warming, bushings softening).

If every loop's gain grows by d per playout, the response to the drive just played is (1 + d) y_k
at the next playout, so a pair's response change is dy = d y_k + (1 + d) G delta: part of it is
the drift, not the step. A fixed gain then settles at an error of about d / alpha, and hindsight
gains measured on such pairs are biased. This shaper measures the drift per response channel.
On the first step's pair (along Z r, like the initial playout) only on a rig the nonlinearity
gate measured linear to ``linear_index``: its response is then the initial one's scaled per band as the drive was,
times (1 + d) (:func:`first_pair_drift`). From every later pair (on any rig): per gain band the
parts of Y_k = R - E_k and DY orthogonal to the error E_k (the step's direction, Z E_k, answers
along E_k; a complex multiple per band absorbs the model's error there), and

    d_c = Re sum_b <Y_perp, DY_perp>_b / sum_b <Y_perp, Y_perp>_b    (response channel c).

The channels' estimates are pooled into one drift for the rig, used only where they agree
(``spread``: every loop of a warming rig drifts alike, a level dependence shows in one channel),
where it is between ``min_rate`` (a non-drifting rig's estimate is noise around 0) and
``max_rate`` (larger is the rig's level dependence), and for a later pair where the previous
pair's estimate had its sign and size (within ``spread``: a drift is steady, a rig's transient
answer early in a campaign is not). Then (1) before a pair's
gains are measured its response change is cleared of the drift, dy - d y_k, so the gain rule and
the later shapers see the step's own answer, and (2) the next step's error anticipates the next
playout's drift: it corrects r / (1 + d) - y_k = e_k - (d / (1 + d)) r (eq 3 for a rig that will be
(1 + d) times stiffer), and (3) a step is accepted when it beats what the last drive would answer
at the next playout, (1 + d) y_k. Axis convention: records are samples x channels.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..checks import check, finite
from ..context import CampaignContext
from ..pair import Pair, ShapedError
from ..state import CampaignState
from .base import Shaper, ShaperOptions


@dataclass(frozen=True)
class DriftOptions(ShaperOptions):
    """Drift's options.

    Parameters
    ----------
    min_rate : float
        The least drift per playout (a fraction of the response) acted on.
    max_rate : float
        The most: a larger apparent drift is the rig's level dependence, not a drift (0.05: oil
        warming changes a loop's gain by a few per cent over a campaign, not per playout).
    spread : float
        The channels' estimates must agree within this factor of the pooled one (every loop of a
        warming rig drifts alike; a level dependence shows in one channel), and two successive
        pairs' within this factor of each other.
    linear_index : float
        The first step's pair measures a drift only on a rig whose nonlinearity index (the
        gate's) is at most this: linear to better than the drifts it is to see (the zoo's linear
        rig 0.3 %; a corner on a smooth road 6 %, whose level dependence reads as a 4 % drift).
    """

    min_rate: float = 0.002
    max_rate: float = 0.05
    spread: float = 2.0
    linear_index: float = 0.01

    part = "drift"
    requires = ("band-gains", "nonlinearity-gate")

    def __post_init__(self) -> None:
        check(f"qnilc.{self.part}.min_rate", finite(self.min_rate) and 0 <= self.min_rate < 1, self.min_rate)
        check(f"qnilc.{self.part}.max_rate", finite(self.max_rate) and self.min_rate < self.max_rate < 1,
              self.max_rate, "min_rate < max_rate < 1")
        check(f"qnilc.{self.part}.spread", finite(self.spread) and self.spread >= 1, self.spread)
        check(f"qnilc.{self.part}.linear_index", finite(self.linear_index) and 0 <= self.linear_index < 1,
              self.linear_index)


@dataclass
class DriftMemory:
    estimate: float = 0.0                       # the last pair's pooled drift per playout (unconfirmed)
    rate: float = 0.0                           # the drift per playout in force (0: none)


def drift_rates(error_lines: np.ndarray, target_lines: np.ndarray, change_lines: np.ndarray,
                band_index: np.ndarray) -> np.ndarray:
    """Per response channel, the drift of one pair (module docstring): the real coefficient of
    Y_k = R - E_k in DY beyond a complex multiple of E_k per band.

    Parameters
    ----------
    error_lines, target_lines, change_lines : ndarray
        E_k, R and DY on the bands' lines, lines x channels.
    band_index : ndarray
        The band of each line (-1: none).

    Returns
    -------
    rates, weights : ndarray
        Per channel: the drift (0 where the pair says nothing) and its weight, sum_b <Y_perp, Y_perp>_b
        relative to the channel's target power on these lines.
    """
    lines = min(error_lines.shape[0], change_lines.shape[0], np.asarray(band_index).shape[0])
    bands = np.asarray(band_index)[:lines]
    masks = [bands == b for b in range(int(bands.max(initial=-1)) + 1)]
    channels = error_lines.shape[1]
    num, den, power = np.zeros(channels), np.zeros(channels), np.zeros(channels)
    for c in range(channels):              # a channel at a time: no record-of-lines temporaries
        e, dy, r = error_lines[:lines, c], change_lines[:lines, c], target_lines[:lines, c]
        y = r - e
        for sel in masks:
            eb, yb, db = e[sel], y[sel], dy[sel]
            ee = float(np.vdot(eb, eb).real)
            if ee > 0:
                y_perp = yb - eb * (np.vdot(eb, yb) / ee)
                d_perp = db - eb * (np.vdot(eb, db) / ee)
            else:
                y_perp, d_perp = yb, db
            num[c] += float(np.vdot(y_perp, d_perp).real)
            den[c] += float(np.vdot(y_perp, y_perp).real)
        power[c] = float(np.vdot(r, r).real)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0), den / np.where(power > 0, power, 1.0)


class Drift(Shaper):
    """Measures the rig's drift per playout and takes it out of the pairs and into the next step."""

    Memory = DriftMemory

    def correct(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        rate = self.memory(state).rate
        if rate == 0.0 or state.response is None:
            return
        pair.change = pair.change - rate * state.response              # the step's own answer

    def anticipate(self, response: np.ndarray, state: CampaignState) -> np.ndarray:
        rate = self.memory(state).rate
        return response if rate == 0.0 else (1.0 + rate) * response

    def shape(self, error: ShapedError, ctx: CampaignContext, state: CampaignState) -> bool:
        rate = self.memory(state).rate
        if rate == 0.0:
            return False
        error.samples[ctx.section] -= (rate / (1.0 + rate)) * ctx.target
        return True

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        mem = self.memory(state)
        if self.gains.band_index is None:
            return
        if pair.planned:
            estimate = self._first(pair, ctx)
            mem.estimate = estimate if estimate is not None else 0.0
            mem.rate = estimate if estimate is not None and self._credible(estimate) else 0.0
            return
        rates, weights = drift_rates(pair.error_lines(), pair.target_lines(), pair.change_lines(),
                                     self.gains.band_index)
        pooled = self._pooled(mem.rate + rates, weights)
        previous, mem.estimate = mem.estimate, (pooled if pooled is not None else 0.0)
        agree = (pooled is not None and previous != 0.0 and np.sign(previous) == np.sign(pooled)
                 and max(abs(previous), abs(pooled)) <= self.opt.spread * min(abs(previous), abs(pooled)))
        mem.rate = pooled if agree and pooled is not None and self._credible(pooled) else 0.0

    def _credible(self, rate: float) -> bool:
        return self.opt.min_rate <= abs(rate) <= self.opt.max_rate

    def _pooled(self, rates: np.ndarray, weights: np.ndarray) -> Optional[float]:
        """One drift for the rig: the channels' weighted mean, if they agree (``spread``); else None."""
        if not np.any(weights > 0):
            return None
        pooled = float(np.sum(rates * weights) / np.sum(weights))
        live = weights > 1e-3 * weights.max()
        same = np.all(np.sign(rates[live]) == np.sign(pooled))
        if pooled == 0.0 or not same or np.max(np.abs(rates[live])) > self.opt.spread * abs(pooled):
            return None
        return pooled

    def _first(self, pair: Pair, ctx: CampaignContext) -> Optional[float]:
        """The first step's pair on a rig the gate called linear: its response is the initial one's,
        per band scaled as the drive was (level + g_b) / level, times (1 + d)."""
        index = pair.notes.get("nonlinearity_index")
        if index is None or index > self.opt.linear_index or pair.played is None:
            return None
        band = self.gains.band_index
        assert band is not None
        level = ctx.initial_level
        y0 = pair.target_lines() - pair.error_lines()
        lines = y0.shape[0]
        per_line = np.where(band[:lines] >= 0, np.asarray(pair.played)[np.clip(band[:lines], 0, None)], 0.0)
        scaled = y0 * ((level + per_line) / level)[:, None]
        ratio = first_pair_drift(scaled, y0 + pair.change_lines(), pair.notes.get("shape_lines")) - 1.0
        power = np.einsum("lc,lc->c", scaled.conj(), scaled).real
        target = np.einsum("lc,lc->c", pair.target_lines().conj(), pair.target_lines()).real
        return self._pooled(ratio, power / np.where(target > 0, target, 1.0))


def first_pair_drift(expected: np.ndarray, first: np.ndarray, shape_lines: Optional[np.ndarray] = None) -> np.ndarray:
    """Per channel, the real coefficient of ``expected`` (the initial response scaled to the first
    step's drive) in ``first`` (its response), with the shape correction's lines a second regressor."""
    out = np.ones(first.shape[1])
    for c in range(first.shape[1]):
        cols = [expected[:, c]] + ([shape_lines[:first.shape[0], c]] if shape_lines is not None else [])
        a = np.stack(cols, axis=1)
        coef, *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]), np.concatenate([first[:, c].real, first[:, c].imag]),
                                   rcond=None)
        out[c] = float(coef[0])
    return out
