"""Window gains: where along the record the last step overshot or fell short, on a nonlinear rig.

On a rig that is not linear at target level (a progressive bumper, snubbing bushings, a
saturating valve, friction, the corners of a vehicle) the rig's answer to a small drive change
depends on where along the record it is played: the linearisation about the road trajectory
is time-varying. The step Z e, with one complex gain per band, treats the record as time
invariant, and what is left after a step is largely that time variation: measured on the
corner, a real gain per channel and window of 0.5 s (25 periods of the band's 50 Hz) chosen in hindsight on a played pair leaves
20-30 % less of the vertical error than the band gains did. From each accepted pair this
shaper measures each window's hindsight gain relative to its channel's, beta_w / beta_c with
beta = <e, dy> / <dy, dy> (:func:`window_gains`: clipped, shrunk towards 1 where the window's
response change is small) and scales the next step's error by it there before Z: a window
where the step overshot is asked for less, one where it fell short for more. Only on a rig the
nonlinearity gate called nonlinear (``pair.notes["nonlinear"]``); the first step's pair, which
played from 10 % to full level at once, gives gains in the narrower ``first_range``. It leaves
its window sums on the pair (``pair.notes["window_sums"]``) for the channel gains.

Axis convention: records are samples x channels; window sums are windows x channels.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ...windows import scale_in_place, window_length, window_sums
from ..checks import check, finite, fraction_range
from ..context import CampaignContext
from ..pair import Pair, ShapedError
from ..state import CampaignState
from .base import Shaper, ShaperOptions


@dataclass(frozen=True)
class WindowGainOptions(ShaperOptions):
    """Window gains' options.

    Parameters
    ----------
    window_periods : float
        Window length in periods of the band's upper edge (> 0): 25, 0.5 s at 50 Hz; a window
        holds a few cycles of the slowest error the band gains leave, and the same share of
        the band at every rate and band.
    range : tuple of float
        (lo, hi), 0 < lo <= 1 <= hi: the range of a window's relative gain.
    first_range : tuple of float
        The same for the gains from the planned first step's pair.
    """

    window_periods: float = 25.0
    range: tuple[float, float] = (0.5, 2.0)
    first_range: tuple[float, float] = (0.8, 1.25)

    part = "window-gains"
    requires = ("band-gains", "nonlinearity-gate")

    def __post_init__(self) -> None:
        check(f"qnilc.{self.part}.window_periods", finite(self.window_periods) and self.window_periods > 0,
              self.window_periods)
        for name in ("range", "first_range"):
            object.__setattr__(self, name, fraction_range(f"qnilc.{self.part}.{name}", getattr(self, name),
                                                          around_one=True))


@dataclass
class WindowGainMemory:
    gain: Optional[np.ndarray] = None           # the next step's error scale per window x response channel


class WindowGains(Shaper):
    """The next error scaled per window and channel by the last pair's relative hindsight gains."""

    Memory = WindowGainMemory

    def shape(self, error: ShapedError, ctx: CampaignContext, state: CampaignState) -> bool:
        gain = self.memory(state).gain
        if gain is None:
            return False
        scale_in_place(error.samples, gain, window_length(self.opt.window_periods, ctx.band[1], ctx.sample_rate))
        return True

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        mem = self.memory(state)
        mem.gain = None
        if not pair.notes.get("nonlinear"):
            return
        window = window_length(self.opt.window_periods, ctx.band[1], ctx.sample_rate)
        n, m = pair.change.shape
        cross, power, energy = (np.zeros((n // window, m)) for _ in range(3))
        for c in range(m):                          # a channel at a time: no record-sized copy of e
            col = slice(c, c + 1)
            cross[:, col], energy[:, col], power[:, col] = window_sums(pair.change[:, col], pair.error_columns(col),
                                                                       window)
        lo, hi = self.opt.first_range if pair.planned else self.opt.range
        mem.gain = window_gains(cross, power, lo=lo, hi=hi)
        pair.notes["window_sums"] = (cross, power, energy)
        pair.notes.setdefault("acting_next", set()).add(self.name)


def window_gains(cross: np.ndarray, change: np.ndarray, *, lo: float, hi: float) -> np.ndarray:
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
