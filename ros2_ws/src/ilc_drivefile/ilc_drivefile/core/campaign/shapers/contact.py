"""Contact windows: where a stop made the response change far larger than the model predicted.

A stiff stop reached at target level (a rebound or jounce bumper in contact for a few tenths
of a second at a few road events) makes the rig locally much stiffer than the identified,
small-amplitude model: in those windows the drive change Z e asks for is several times what
the force error needs, the step overshoots there, and since the overshoot is a few impacts
the band gains cannot correct it without slowing every other part of the record
(the stiff rebound stops of `benchmark_convergence --variants`; CHANGELOG.md, 2026-12-14). From each accepted pair this shaper finds
such windows per response channel — the response change in a window is ``threshold`` times
(or more) what the step was predicted to change there, relative to the channel as a whole —
and returns the factor by which the next step's error is scaled there before Z (the drive
change becomes the local compliance's, not the free suspension's).

Only a channel where the evidence is clear is scaled: the windows are few (at most
``max_share`` of them), they carry more than the average window's predicted change, they
hold at least ``min_excess`` of the channel's unexplained response change, and outside them
the channel's response change is mostly what was predicted (squared coherence at least
``min_coherence``: not a channel at its noise floor). Elsewhere the factor is 1, so a rig without such contact
is driven exactly as without this rule.

The model predicted the step's response change p = taper x (the played band gains on e'),
e' being what the step was made from (the target for the planned first step, else the error as
scaled by the contact windows then in force): Z is the model's inverse in band. The windows
yield to the window gains: no contact windows are taken from a pair whose step was made with
window gains, nor, after the first pair, once window gains will act on the next step (both
scale down the same overshooting windows; the first pair still gives both, its window gains
being narrow and the contact windows' first correction what the stiff stops need).

Axis convention: records are samples x channels; window sums are windows x channels.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ...windows import scale_in_place, scale_samples, window_length, window_sums
from ..checks import check, finite
from ..context import CampaignContext
from ..pair import Pair, ShapedError
from ..state import CampaignState
from .base import Shaper, ShaperOptions


@dataclass(frozen=True)
class ContactOptions(ShaperOptions):
    """Contact windows' options (the rule of :func:`contact_scale`).

    Parameters
    ----------
    window_periods : float
        Window length in periods of the band's upper edge (> 0): 6.25, 0.125 s at 50 Hz (a
        stop's contact lasts a few of the band's fastest cycles).
    threshold : float
        The local amplification, relative to the channel's own, that marks a contact window (> 1).
    max_share : float
        A channel is scaled only if its contact windows are at most this share of its windows (0..1].
    min_excess : float
        ... and hold at least this share of its unexplained response change (0..1).
    min_coherence : float
        ... and outside them its response change is what was predicted to this squared coherence (0..1).
    max_scale : float
        A window's error is scaled down by at most this factor (>= 1).
    """

    window_periods: float = 6.25
    threshold: float = 1.5
    max_share: float = 0.1
    min_excess: float = 0.5
    min_coherence: float = 0.5
    max_scale: float = 8.0

    part = "contact-windows"
    requires = ("band-gains",)

    def __post_init__(self) -> None:
        name = f"qnilc.{self.part}"
        check(f"{name}.window_periods", finite(self.window_periods) and self.window_periods > 0,
              self.window_periods)
        check(f"{name}.threshold", finite(self.threshold) and self.threshold > 1, self.threshold)
        check(f"{name}.max_share", finite(self.max_share) and 0 < self.max_share <= 1, self.max_share)
        check(f"{name}.min_excess", finite(self.min_excess) and 0 <= self.min_excess <= 1, self.min_excess)
        check(f"{name}.min_coherence", finite(self.min_coherence) and 0 <= self.min_coherence <= 1,
              self.min_coherence)
        check(f"{name}.max_scale", finite(self.max_scale) and self.max_scale >= 1, self.max_scale)


@dataclass
class ContactMemory:
    scale: Optional[np.ndarray] = None          # the next error's scale per window x response channel


class ContactWindows(Shaper):
    """The next error scaled down in the windows where a stop made the step answer far more than predicted."""

    Memory = ContactMemory

    def shape(self, error: ShapedError, ctx: CampaignContext, state: CampaignState) -> bool:
        scale = self.memory(state).scale
        if scale is None or not np.any(scale != 1.0):
            return False
        scale_in_place(error.samples, scale, window_length(self.opt.window_periods, ctx.band[1], ctx.sample_rate))
        return True

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        mem = self.memory(state)
        if "window-gains" in pair.shaped or (not pair.planned and "window-gains" in pair.notes.get("acting_next", ())):
            mem.scale = None                      # the window gains take over (module docstring)
            return
        mem.scale = self._scale(pair, ctx, mem.scale if not pair.planned else None)

    def _scale(self, pair: Pair, ctx: CampaignContext, old: Optional[np.ndarray]) -> np.ndarray:
        """The contact windows of the pair: p a channel at a time (single precision: a detector's
        accuracy), its window sums with dy, and :func:`contact_scale`."""
        assert self.gains.band_index is not None and pair.played is not None
        n, m = pair.change.shape
        window = window_length(self.opt.window_periods, ctx.band[1], ctx.sample_rate)
        lines = self.gains.lines
        band = self.gains.band_index[:lines]
        per_line = np.where(band >= 0, np.asarray(pair.played)[np.clip(band, 0, None)], 0.0)
        scaled = old is not None and bool(np.any(old != 1.0))
        made_from = None if scaled else (pair.target_lines() if pair.planned else pair.error_lines())
        sums = [np.zeros((n // window, m)) for _ in range(3)]
        buf = np.zeros((n // 2 + 1, 1), dtype=np.complex64)
        for c in range(m):
            col = slice(c, c + 1)
            if made_from is not None:
                spec = made_from[:, col]
            else:
                e = pair.error_columns(col)
                assert old is not None
                if np.any(old[:, col] != 1.0):
                    e *= scale_samples(old[:, col], n, window)
                spec = np.fft.rfft(e, axis=0)[:lines]
            buf[:lines] = spec * per_line[:, None]
            p = np.fft.irfft(buf, n=n, axis=0)
            p *= ctx.taper[:, None]
            for acc, part in zip(sums, window_sums(pair.change[:, col], p, window)):
                acc[:, col] = part
        o = self.opt
        return contact_scale(*sums, threshold=o.threshold, max_share=o.max_share, min_excess=o.min_excess,
                             min_coherence=o.min_coherence, max_scale=o.max_scale)


def contact_scale(cross: np.ndarray, predicted: np.ndarray, measured: np.ndarray, *, threshold: float,
                  max_share: float, min_excess: float, min_coherence: float, max_scale: float) -> np.ndarray:
    """The next step's error scale per window and channel (1 outside contact windows).

    With a_c = sum_w <dy, p> / sum_w <p, p> the channel's own ratio of measured to predicted
    change, a window's local amplification is r_w = <dy, p>_w / (a_c <p, p>_w). A window is
    a contact window when r_w >= ``threshold`` and <p, p>_w exceeds the channel's mean
    window (a_c includes the contact windows, which makes the test conservative; measured
    against a_c over the other windows alone, more windows pass on the mild bump stops, and
    the playouts saved and lost there were a coin toss). A channel is scaled only when its
    contact windows are at most ``max_share`` of the windows, hold at least ``min_excess`` of ||dy - a_c p||^2, a_c > 0,
    and outside them its response change is what was predicted (squared coherence
    (sum <dy, p>)^2 / (sum <p, p> sum <dy, dy>) over the other windows at least
    ``min_coherence``: not a channel at its noise floor). There the scale is
    1 / min(r_w, ``max_scale``).

    Parameters
    ----------
    cross, predicted, measured : ndarray
        :func:`window_sums`, windows x channels.
    threshold, max_share, min_excess, min_coherence, max_scale : float
        The rule above.

    Returns
    -------
    ndarray
        Windows x channels, in [1 / max_scale, 1].
    """
    cross = np.asarray(cross, dtype=np.float64)
    predicted = np.asarray(predicted, dtype=np.float64)
    measured = np.asarray(measured, dtype=np.float64)
    scale = np.ones_like(cross)
    if cross.shape[0] == 0:
        return scale
    big = predicted > predicted.mean(axis=0, keepdims=True)

    def ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)

    a = ratio(cross.sum(axis=0), predicted.sum(axis=0))
    ok = (a[None, :] > 0) & (predicted > 0)
    local = np.where(ok, cross / np.where(ok, a[None, :] * predicted, 1.0), 1.0)       # r_w
    hot = (local >= threshold) & big & ok
    rest = ~hot
    excess = np.maximum(measured - 2.0 * a[None, :] * cross + (a ** 2)[None, :] * predicted, 0.0)  # ||dy - a p||^2_w
    held = (excess * hot).sum(axis=0) / np.maximum(excess.sum(axis=0), 1e-300)
    num, den, dd = (cross * rest).sum(axis=0), (predicted * rest).sum(axis=0), (measured * rest).sum(axis=0)
    coherence = ratio(num ** 2, den * dd)
    scaled = ((a > 0) & hot.any(axis=0) & (hot.mean(axis=0) <= max_share) & (held >= min_excess)
              & (coherence >= min_coherence))
    chosen = hot & scaled[None, :]
    scale[chosen] = 1.0 / np.minimum(local[chosen], float(max_scale))
    return scale
