"""Channel gains and band channel gains: a channel that wanted a different step from the pooled one gets it.

The band gains pool every response channel, weighted by w_c^2, so a channel that wanted a
smaller or larger step than the others gets their compromise (on a corner on its bump stop
the vertical channel, which carries most of the energy, sets the pooled gain, and the
horizontal ones wanted 5-10 % more or less, on the same side pair after pair).
:func:`channel_gains` gives each channel's hindsight gain relative to the pooled one, where
the step moved the channel along its error and the previous pair's ratio was on the same side
of 1. Two shapers use it, on a rig the nonlinearity gate called nonlinear:

* :class:`ChannelGains` — per response channel over the record (from the window gains' window
  sums, ``pair.notes["window_sums"]``), scaling the next error channel by channel;
* :class:`BandChannelGains` — per gain band and channel (from the pair's band lines), from the
  second pair on (the first one's ratio would be set by its change of level), scaling the next
  error's spectrum band by band and channel by channel before Z.

Axis convention: per channel (last axis), or per band x channel.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ...stepgains import band_sums
from ..checks import check, finite, fraction_range
from ..context import CampaignContext
from ..pair import Pair, ShapedError
from ..state import CampaignState
from .base import Shaper, ShaperOptions


@dataclass(frozen=True)
class ChannelGainOptions(ShaperOptions):
    """``range``: (lo, hi), 0 < lo <= 1 <= hi, the range of a channel's ratio; ``coherence``: the
    least squared coherence of a channel's error and response change for its ratio to be used."""

    range: tuple[float, float] = (0.5, 2.0)
    coherence: float = 0.5

    part = "channel-gains"
    requires = ("window-gains",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "range", fraction_range(f"qnilc.{self.part}.range", self.range, around_one=True))
        check(f"qnilc.{self.part}.coherence", finite(self.coherence) and 0 <= self.coherence <= 1, self.coherence)


@dataclass(frozen=True)
class BandChannelGainOptions(ChannelGainOptions):
    """The same per gain band and channel."""

    part = "band-channel-gains"
    requires = ("band-gains", "nonlinearity-gate")


@dataclass
class ChannelGainMemory:
    ratio: Optional[np.ndarray] = None          # the last pair's ratio (per channel, or band x channel)
    gain: Optional[np.ndarray] = None           # the next error's scale (None: none)


class ChannelGains(Shaper):
    """The next error scaled per response channel by its hindsight gain relative to the pooled one."""

    Memory = ChannelGainMemory

    def shape(self, error: ShapedError, ctx: CampaignContext, state: CampaignState) -> bool:
        gain = self.memory(state).gain
        if gain is None:
            return False
        for c in np.flatnonzero(gain != 1.0):
            error.samples[:, c] *= gain[c]
        return True

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        mem = self.memory(state)
        mem.gain = None
        sums = pair.notes.get("window_sums")
        if not pair.notes.get("nonlinear") or sums is None:
            return
        cross, power, energy = sums
        lo, hi = self.opt.range
        mem.gain, mem.ratio = channel_gains(cross.sum(axis=0), power.sum(axis=0), energy.sum(axis=0), ctx.weights,
                                            None if pair.planned else mem.ratio, lo=lo, hi=hi,
                                            min_coherence=self.opt.coherence)


class BandChannelGains(ChannelGains):
    """The next error's spectrum scaled per gain band and channel before Z."""

    def shape(self, error: ShapedError, ctx: CampaignContext, state: CampaignState) -> bool:
        gain = self.memory(state).gain
        if gain is None:
            return False
        assert self.gains.band_index is not None
        error.band_scale = (self.gains.band_index, gain)
        return True

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        mem = self.memory(state)
        mem.gain = None
        if not pair.notes.get("nonlinear"):
            return
        assert self.gains.band_index is not None
        sums = band_sums(pair.error_lines(), pair.change_lines(), self.gains.band_index)
        lo, hi = self.opt.range
        previous = np.ones_like(sums[0]) if pair.planned else mem.ratio
        scale, mem.ratio = channel_gains(*sums, ctx.weights, previous, lo=lo, hi=hi, min_coherence=self.opt.coherence)
        mem.gain = scale if np.any(scale != 1.0) else None


def channel_gains(cross: np.ndarray, change: np.ndarray, error_power: np.ndarray, weights: np.ndarray,
                  previous: "np.ndarray | None", *, lo: float, hi: float,
                  min_coherence: float) -> tuple[np.ndarray, np.ndarray]:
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
