"""The step gain rule of QNILC: what a step's gains are, how a played pair measures them, how the next are chosen.

Two rules, each with its typed options:

* :class:`GlobalGain` — one real gain per step, the paper's eq 26 on the pair (time domain);
* :class:`BandGains` — a complex gain per frequency band (eq 20 takes alpha in C: a gain and a
  phase per band), from the pair's spectra on the bands' lines; a band whose pair explains
  little of its error moves towards the classical gain (``coherence_shrink``), a band whose
  gain collapsed to zero plays the classical gain next (``fallback_gain``).

Both clip to ``max_gain`` and, for the first step's gain from the initial 10 % playout, shrink
it towards the model's gain 1 by ``initial_trust`` (at most ``initial_overshoot`` times the
measured one). Records are samples x channels.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import numpy as np

from ..ilc import optimal_gain
from ..stepgains import apply_gains, band_gains, band_lines, clip_gains, log_band_edges, positive, trusted_gains
from .checks import check, finite, fraction_range
from .context import CampaignContext
from .pair import Pair


@dataclass(frozen=True)
class GainOptions:
    """What every gain rule has.

    Parameters
    ----------
    max_gain : float
        Measured gains are clipped to [0, max_gain] (a complex gain to |alpha| <= max_gain, Re alpha >= 0).
    initial_trust : float
        With the schedule's ``initial_estimate``: how far the first step trusts the gains the
        initial playout measured, 0..1: it plays alpha^t (|alpha|^t at t arg alpha); 1 = as
        measured (eq 26 on the initial pair), 0 = the model's gain 1, 0.5 their geometric mean.
        The initial playout and the identification are both made below the target level and
        err in opposite directions on the zoo (docs/method.md).
    initial_overshoot : float
        ``initial_trust`` < 1: the shrunk first gain is at most this many times the measured one,
        so the response the initial pair predicts for the first step is at most this many times
        the target (>= 1).
    """

    max_gain: float = 2.0
    initial_trust: float = 1.0
    initial_overshoot: float = 1.25

    def __post_init__(self) -> None:
        name = f"qnilc.gains.{type(self).rule}"
        check(f"{name}.max_gain", finite(self.max_gain) and self.max_gain > 0, self.max_gain)
        check(f"{name}.initial_trust", finite(self.initial_trust) and 0 <= self.initial_trust <= 1,
              self.initial_trust)
        check(f"{name}.initial_overshoot", isinstance(self.initial_overshoot, (int, float, np.integer, np.floating))
              and not isinstance(self.initial_overshoot, bool) and not np.isnan(self.initial_overshoot)
              and self.initial_overshoot >= 1, self.initial_overshoot)

    rule = ""


@dataclass(frozen=True)
class GlobalGainOptions(GainOptions):
    """One real gain per step (the paper's eq 26)."""

    rule = "global"


@dataclass(frozen=True)
class BandGainOptions(GainOptions):
    """A complex gain per frequency band (eq 20 with alpha in C).

    Parameters
    ----------
    bands_per_decade : float
        Gain bands a decade of the control band: the bands are log-spaced between its edges
        (:func:`~ilc_drivefile.core.stepgains.log_band_edges`), the first from 0; every line
        up to the band's upper edge, where Z acts, has a gain. 2.2 a decade makes the 0.25-50 Hz
        band five bands (0, 0.72, 2.1, 6.0, 17, 50 Hz).
    fallback_gain : float
        The classical gain played where the measured gains give no step: a band whose hindsight
        gain collapsed to zero plays it on the next step, and the safeguard's first halving plays
        ``fallback_gain`` x Z e (docs/method.md); 0 = neither. 0 <= fallback_gain <= max_gain.
    coherence_shrink : bool
        The next step's gain in band b is w_b x (its hindsight gain) + (1 - w_b) x
        ``fallback_gain``, w_b rising linearly from 0 to 1 as rho_b, the squared coherence of the
        played step's response change with the error in that band, goes through ``coherence_trust``.
    coherence_trust : tuple of float
        (lo, hi), 0 <= lo < hi <= 1.
    """

    bands_per_decade: float = 2.2
    fallback_gain: float = 0.0
    coherence_shrink: bool = False
    coherence_trust: tuple[float, float] = (0.3, 0.6)

    rule = "band"

    def __post_init__(self) -> None:
        super().__post_init__()
        check("qnilc.gains.band.bands_per_decade", finite(self.bands_per_decade)
              and 0.1 <= self.bands_per_decade <= 20, self.bands_per_decade, "0.1 to 20")
        check("qnilc.gains.band.fallback_gain", finite(self.fallback_gain)
              and 0 <= self.fallback_gain <= self.max_gain, self.fallback_gain, "0 <= fallback_gain <= max_gain")
        object.__setattr__(self, "coherence_trust",
                           fraction_range("qnilc.gains.band.coherence_trust", self.coherence_trust))
        check("qnilc.gains.band.coherence_shrink", not self.coherence_shrink or self.fallback_gain > 0,
              self.coherence_shrink, "needs fallback_gain > 0: it shrinks towards that gain")


AnyGainOptions = Union[GlobalGainOptions, BandGainOptions]


class GlobalGain:
    """One real gain per step: eq 26 on the played pair (the paper's line search, eqs 20-26)."""

    band_index: Optional[np.ndarray] = None
    lines = 0

    def __init__(self, options: GlobalGainOptions, ctx: CampaignContext) -> None:
        self.opt = options
        self.weights = ctx.weights

    def measured(self, pair: Pair, played: np.ndarray) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """The gain of eq 26 on ``pair`` as measured (unclipped), and no coherence."""
        error = np.asarray(pair.error)
        g = optimal_gain(error, pair.change, float(np.asarray(played).reshape(-1)[0]), self.weights)
        return np.nan_to_num(np.array([g]), nan=0.0), None

    def measure(self, pair: Pair, played: np.ndarray) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """The gains along the played direction (clipped) and each band's coherence (or None)."""
        g, rho = self.measured(pair, played)
        return clip_gains(g, self.opt.max_gain), rho

    def measure_initial(self, pair: Pair, level: float) -> tuple[np.ndarray, np.ndarray]:
        """The first step's gains along Z r from the initial pair: shrunk by ``initial_trust``
        (at most ``initial_overshoot`` times as measured), and as measured; both clipped."""
        g = self.measured(pair, np.array([level]))[0]
        return (clip_gains(trusted_gains(g, self.opt.initial_trust, self.opt.initial_overshoot), self.opt.max_gain),
                clip_gains(g, self.opt.max_gain))

    def apply(self, direction: np.ndarray, gains: np.ndarray) -> np.ndarray:
        """The drive step alpha d."""
        return apply_gains(direction, gains, self.band_index)

    def next_gains(self, gains: np.ndarray, coherence: Optional[np.ndarray]) -> np.ndarray:
        """The next step's gains from this step's hindsight ones (clipped)."""
        return clip_gains(gains, self.opt.max_gain)

    def fallback(self, gains: np.ndarray) -> Optional[np.ndarray]:
        """The classical gains that replace ``gains`` when they give no descent (None: none)."""
        return None


class BandGains(GlobalGain):
    """A complex gain per frequency band (eq 20 with alpha in C) from the pair's band lines."""

    def __init__(self, options: BandGainOptions, ctx: CampaignContext) -> None:
        super().__init__(options, ctx)     # type: ignore[arg-type]
        self.opt: BandGainOptions = options
        self.edges = log_band_edges(ctx.band, options.bands_per_decade)
        self.band_index = band_lines(ctx.num_samples, ctx.sample_rate, self.edges)
        used = np.flatnonzero(self.band_index >= 0)
        self.lines = int(used[-1]) + 1 if used.size else 0

    @property
    def bands(self) -> int:
        return int(self.band_index.max(initial=-1)) + 1

    def measured(self, pair: Pair, played: np.ndarray) -> tuple[np.ndarray, Optional[np.ndarray]]:
        power = float(pair.change_power() @ (np.asarray(self.weights, dtype=np.float64) ** 2))
        m = band_gains(pair.error_lines(), pair.change_lines(), power, self.weights, self.band_index, played)
        return m.gains, m.coherence

    def next_gains(self, gains: np.ndarray, coherence: Optional[np.ndarray]) -> np.ndarray:
        """Clipped; a band at zero plays ``fallback_gain``, and with ``coherence_shrink`` every
        band moves towards it by how little the pair explained there."""
        prior = clip_gains(gains, self.opt.max_gain)
        fb = self.opt.fallback_gain
        if fb <= 0:
            return prior
        prior = np.where(positive(prior), prior, fb).astype(prior.dtype)
        if not self.opt.coherence_shrink or coherence is None:
            return prior
        lo, hi = self.opt.coherence_trust
        w = np.clip((coherence - lo) / (hi - lo), 0.0, 1.0)
        return (w * prior + (1.0 - w) * fb).astype(prior.dtype)

    def fallback(self, gains: np.ndarray) -> Optional[np.ndarray]:
        if self.opt.fallback_gain <= 0:
            return None
        return np.full(gains.shape, self.opt.fallback_gain, dtype=gains.dtype)



def make_gain_rule(options: AnyGainOptions, ctx: CampaignContext) -> GlobalGain:
    """The gain rule of ``options``."""
    return BandGains(options, ctx) if isinstance(options, BandGainOptions) else GlobalGain(options, ctx)
