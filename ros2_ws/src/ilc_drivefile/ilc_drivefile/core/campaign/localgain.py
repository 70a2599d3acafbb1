"""Local gains: a learning gain per response channel and time window, applied to the error.

The paper's gain (eqs 20-26) is one number for the whole record: the line search along
d = Z e. On a rig whose nonlinearity depends on where it is in the record (a bump stop
touched only under braking jounce, friction that sticks only at the slow turning points, a
valve that saturates only on the fast peaks) the best gain differs along the record and
between channels, and one gain is the compromise the worst channel and instant set.

Model: the identified FRF is right up to a slowly varying output gain per response channel,
G(u_k + s) - G(u_k) ~ K(t) G_hat s, with K_c(t) the local (level-dependent) gain of channel c.
The step asks the model for the response change g(t) e(t) (g per channel, smooth in time) and
plays s = Z (g e) (eq 14 with the gain moved in front of Z); the played pair (s, dy) measures,
in every window j and channel c, the line-search factor of eq 26 restricted to that window,

    beta_cj = <dy, e>_cj / <dy, dy>_cj   (inner products weighted by the window),

and the gain that step should have had is g_cj beta_cj (the hindsight gain, per window). With
one window and all channels tied this is exactly eq 26 on the played pair. Windows are the
hat functions of a linear interpolation between centres ``window_s / 2`` apart (a partition
of unity, so g(t) is the piecewise-linear interpolation of the window gains); a window with
almost no response change (the lead-in and lead-out) is shrunk towards the record's gain by a
light ridge (``shrink`` = 1 % of the mean window energy: a guard, not a prior — the measured
campaigns do not change between 1 % and 100 %), a channel with none towards the global gain.
One gain per window is shared by all channels (the default); a gain per channel and window
(``per_channel``) measured worse: on a coupled rig a channel's response change is dominated by
the other drives' coupling, its hindsight gain collapses and the channel stalls.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..ilc import search_direction
from ..stepgains import trusted_gains
from .context import CampaignContext


class LocalGainRule:
    """Measuring (:meth:`measure`) and playing (:meth:`step`) gains per channel and time window.

    Gains are arrays of shape (channels, windows). ``direction`` for this rule is the error
    e_k the step corrects (the model is asked for g e), not the drive direction Z e.
    """

    def __init__(self, ctx: CampaignContext, window_s: float, max_gain: float, shrink: float = 0.01,
                 per_channel: bool = True) -> None:
        n = ctx.num_samples
        self.hop = max(1.0, 0.5 * window_s * ctx.sample_rate)          # samples between window centres
        pos = np.arange(n) / self.hop
        self.left = np.floor(pos).astype(np.int64)
        self.frac = pos - self.left
        self.windows = int(self.left[-1]) + 2
        self.weights = ctx.weights
        self.taper = ctx.taper
        self.channels = ctx.target.shape[1]
        self.max_gain = float(max_gain)
        self.shrink = float(shrink)
        self.per_channel = bool(per_channel)

    def shape(self) -> tuple[int, int]:
        return self.channels, self.windows

    def _window_sums(self, x: np.ndarray) -> np.ndarray:
        """Sum over samples of x (samples x channels) weighted by every hat window: (channels, windows)."""
        out = np.zeros((x.shape[1], self.windows))
        for c in range(x.shape[1]):
            out[c] = (np.bincount(self.left, (1.0 - self.frac) * x[:, c], minlength=self.windows)
                      + np.bincount(self.left + 1, self.frac * x[:, c], minlength=self.windows)[:self.windows])
        return out

    def signal(self, gains: np.ndarray) -> np.ndarray:
        """g(t) per channel (samples x channels): the window gains interpolated linearly."""
        g = np.broadcast_to(np.asarray(gains, dtype=np.float64), self.shape())
        right = np.minimum(self.left + 1, self.windows - 1)
        return (g[:, self.left] * (1.0 - self.frac) + g[:, right] * self.frac).T

    def measure(self, error: np.ndarray, increment: np.ndarray, played: np.ndarray, trust: float = 1.0,
                max_ratio: float = np.inf) -> np.ndarray:
        """Hindsight gains g beta (see the module docstring) of a step that played ``played``,
        shrunk towards 1 by ``trust`` (:func:`~ilc_drivefile.core.stepgains.trusted_gains`), then clipped."""
        w2 = self.weights[None, :] ** 2
        num = self._window_sums(increment * error * w2)
        den = self._window_sums(increment * increment * w2)
        if not self.per_channel:            # one gain per window for every channel
            num = np.broadcast_to(num.sum(axis=0), num.shape).copy()
            den = np.broadcast_to(den.sum(axis=0), den.shape).copy()
        total = float(den.sum())
        glob = float(num.sum()) / total if total > 0 else 0.0
        ch_den = den.sum(axis=1)
        ch = np.where(ch_den > 1e-12 * max(total, 1e-300), num.sum(axis=1) / np.where(ch_den > 0, ch_den, 1.0), glob)
        tau = self.shrink * ch_den / self.windows
        beta = (num + tau[:, None] * ch[:, None]) / np.maximum(den + tau[:, None], 1e-300)
        beta = np.where((den + tau[:, None]) > 0, beta, glob)
        g = np.broadcast_to(np.asarray(played, dtype=np.float64), self.shape()) * beta
        return np.clip(trusted_gains(np.nan_to_num(g, nan=0.0), trust, max_ratio), 0.0, self.max_gain)

    def measure_with_coherence(self, error: np.ndarray, increment: np.ndarray, played: np.ndarray,
                               trust: float = 1.0, max_ratio: float = np.inf,
                               error_lines: Optional[list] = None,
                               band_channel_sums: Optional[list] = None) -> tuple[np.ndarray, None]:
        """:meth:`measure`, and no coherence (the real window gains have none; see ``GainRule``);
        ``error_lines`` and ``band_channel_sums`` are not filled (the window gains take no
        spectrum of the error)."""
        return self.measure(error, increment, played, trust, max_ratio), None

    def step(self, impedance: object, direction: np.ndarray, gains: np.ndarray) -> np.ndarray:
        """The drive step s = Z (g e) (eq 14, the gain in front of Z), tapered at the record ends."""
        return search_direction(impedance, self.signal(gains) * direction) * self.taper[:, None]  # type: ignore[arg-type]
