"""Scaling the error before Z: the contact windows and the window gains of the accepted pair.

QNILC's step is d = Z e times band gains (:mod:`.qnilc`). Two rules scale e itself, per
response channel and time window, before Z, from what the last accepted pair showed: the
*contact windows* (:mod:`.contact`: a few windows that answered far more than predicted, a stiff
stop in contact) and the *window gains* (:mod:`.windowgain`: on a rig the first step showed
nonlinear, where along the record the step overshot or fell short). :class:`ErrorScaling` holds
the rules' glue to the campaign — which spectra a step's gain measurement should keep for
them, their update after an accepted step, and their application to the next error; their
state lives in the campaign's :class:`~.state.StrategyMemory` (``contact_scale``,
``nonlinearity``, ``window_gain``, ``windowed``, ``channel_ratio``: the window gains carry the
per-channel ratios of :func:`.windowgain.channel_gains` too), so it is checkpointed with the rest.

Axis convention: records are samples x channels; window values are windows x channels.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

from ..spectra import MEMO
from .config import QnilcOptions
from .contact import contact_scale, scale_in_place, scale_samples, window_length, window_sums
from .context import CampaignContext
from .state import CampaignState, StrategyMemory
from .windowgain import band_sums, channel_gains, nonlinearity_index, window_gains
from .windowgain import window_sums as gain_window_sums

__all__ = ["ErrorScaling"]


def _columns(blocks: list) -> list:
    """The per-channel lines of spectra kept as channel groups (``gains_from_pair``'s ``error_lines``)."""
    return [blk[:, j] for blk in blocks for j in range(blk.shape[1])]


class ErrorScaling:
    """The contact windows and window gains of one QNILC campaign (``QnilcOptions``
    ``contact_scaling`` and ``window_gains``); ``rule`` is the strategy's gain rule (its
    ``band_index`` and ``complex_gain`` say whether band gains are played, which both need)."""

    def __init__(self, options: QnilcOptions, rule: Any, local: bool) -> None:
        self.opt = options
        self.rule = rule
        self.local = local
        self.band: Optional[np.ndarray] = None if local else getattr(rule, "band_index", None)
        self.complex_gain = bool(getattr(rule, "complex_gain", False))
        used = np.flatnonzero(self.band >= 0) if self.band is not None else np.zeros(0, dtype=np.int64)
        self._lines = int(used[-1]) + 1 if used.size else 0

    def apply(self, ctx: CampaignContext, mem: StrategyMemory, error: np.ndarray) -> np.ndarray:
        """The next step's error, scaled in place (``error`` is the caller's fresh array): by the
        window gains in force, and down in the contact windows in force."""
        gain = mem.window_gain
        if self.opt.window_gains and gain is not None:
            scale_in_place(error, gain, window_length(self.opt.window_gain_s, ctx.sample_rate))
        scale = mem.contact_scale
        if self.opt.contact_scaling and scale is not None and np.any(scale != 1.0):
            scale_in_place(error, scale, window_length(self.opt.contact_window_s, ctx.sample_rate))
        return error

    def measures_nonlinearity(self, state: CampaignState) -> bool:
        """Whether the step in progress is the planned first one, whose pair gives the rig's
        nonlinearity index (and so wants the error's lines the gain measurement takes)."""
        return self.opt.window_gains and state.memory.planned and self.band_lines() > 0

    def wants_error_lines(self, state: CampaignState) -> bool:
        """Whether the step's gain measurement should keep the error's in-band lines for
        :meth:`after_step` (``gains_from_pair(..., error_lines=[])``)."""
        return self.contact_reuses_error(state) or self.measures_nonlinearity(state)

    def wants_band_channel_sums(self) -> bool:
        """Whether the step's gain measurement should return its per band and channel sums
        (``gains_from_pair(..., band_channel_sums=[])``) for the band channel gains."""
        return self.opt.window_gains and self.opt.band_channel_gains and self.band is not None

    def after_step(self, ctx: CampaignContext, state: CampaignState, response_change: np.ndarray,
                   error_lines: Optional[list], band_channel_sums: Optional[list] = None) -> None:
        """After an accepted step (``state`` still at the pair's start): the window gains and the
        contact windows for the next step. The planned step's target lines are taken once, for both.
        ``band_channel_sums``: the gain measurement's (:meth:`wants_band_channel_sums`), if taken."""
        mem = state.memory
        first = self.measures_nonlinearity(state)
        contact = self.opt.contact_scaling and not self.local
        target_lines = (ctx.target_lines(self.band_lines())                     # e' of the planned step, shared
                        if mem.planned and (first or contact) and self.band_lines() > 0 else None)
        if self.opt.window_gains:
            self._update_window_gains(ctx, state, response_change, error_lines if first else None, target_lines,
                                      band_channel_sums)
        if contact:
            if self.contact_superseded(state):
                mem.contact_scale = None
            else:
                self._update_contact(ctx, state, response_change,
                                     target_lines if mem.planned and target_lines is not None else (error_lines or None))

    def contact_reuses_error(self, state: CampaignState) -> bool:
        """Whether the contact windows can take the error's spectrum from the gain measurement:
        band gains, and the step was made from the error itself (not the planned first step
        along Z r, not an error scaled by contact windows or window gains)."""
        mem = state.memory
        return (self.opt.contact_scaling and not self.local and self.band is not None
                and self.complex_gain and not mem.planned
                and not self.contact_superseded(state)
                and (mem.contact_scale is None or not np.any(mem.contact_scale != 1.0)))

    def gives_window_gains(self, state: CampaignState) -> bool:
        """Whether the accepted pair of the step in progress gives the next step window gains:
        band gains, on a rig its first step showed nonlinear (for the planned first step's
        pair: once its nonlinearity index is measured)."""
        mem = state.memory
        return (self.opt.window_gains and not self.local and self.band is not None
                and mem.nonlinearity is not None
                and float(np.max(mem.nonlinearity)) >= self.opt.nonlinearity_threshold)

    def contact_superseded(self, state: CampaignState) -> bool:
        """No contact windows from this pair: the step was made with window gains (p would not be
        what it was made from), or the next one will be from a later pair (they take over: both
        scaled down the same overshooting windows, measured on the corner at seed 4, Fz 3.24
        against 2.38 %). The planned first step's pair still gives both (its window gains are
        narrow, and the contact windows' first correction is what the stiff stops need)."""
        mem = state.memory
        return mem.windowed or (not mem.planned and self.gives_window_gains(state))

    def _update_contact(self, ctx: CampaignContext, state: CampaignState, response_change: np.ndarray,
                        step_lines: "Optional[list | np.ndarray]" = None) -> None:
        """``contact_scaling``: the contact windows of the accepted pair (:mod:`.contact`).

        The step was d = Z e' (e' the target for the planned first step, else the error as
        scaled by the windows then in force) times the played gains, tapered, so the model
        predicted the response change p = taper x (gains applied to e') (Z is the model's
        inverse in band). With band gains p is formed from e''s spectrum on the bands' lines —
        ``step_lines`` when known: the gain measurement's own (a list of channel groups) when e'
        is the error, the target's (lines x channels) for the planned step — and transformed back
        in single precision (a detector's accuracy; half the time of a double one); p is formed
        a channel at a time, so no record-sized copy is added.
        """
        mem = state.memory
        assert state.response is not None and mem.gains is not None
        n, m = response_change.shape
        window = window_length(self.opt.contact_window_s, ctx.sample_rate)
        sums = [np.zeros((n // window, m)) for _ in range(3)]
        error = ctx.tracking_error(state.response)
        old = mem.contact_scale if (mem.contact_scale is not None and not mem.planned) else None
        band, lines = self.band, self._lines
        if band is not None:
            per_line = np.where(band[:lines] >= 0, np.asarray(mem.gains)[np.clip(band[:lines], 0, None)], 0.0)
        if isinstance(step_lines, np.ndarray):           # the target's lines (the planned step)
            known: Optional[list] = [step_lines[:, j] for j in range(step_lines.shape[1])]
        else:
            known = _columns(step_lines) if step_lines else None
            if step_lines:
                step_lines.clear()

        def predicted_change(col: slice) -> np.ndarray:
            """p for one channel: the played gains on e' (its lines when known), tapered."""
            if known is not None:
                spec = known[col.start][:, None]
                known[col.start] = None             # freed as it is used
            else:
                if mem.planned:
                    e = np.zeros((n, 1))
                    e[ctx.section] = ctx.target[:, col]
                else:
                    e = error.columns(col)
                    if old is not None and np.any(old[:, col] != 1.0):
                        e *= scale_samples(old[:, col], n, window)
                if band is None:
                    return self.rule.apply(e, mem.gains) * ctx.taper[:, None]
                spec = np.fft.rfft(e, axis=0)[:lines]
            buf = np.zeros((n // 2 + 1, 1), dtype=np.complex64)
            buf[:lines] = spec * per_line[:, None]
            p = np.fft.irfft(buf, n=n, axis=0)
            p *= ctx.taper[:, None]
            return p

        for c in range(m):                          # a channel at a time: a few record columns at most
            col = slice(c, c + 1)
            for acc, part in zip(sums, window_sums(response_change[:, col], predicted_change(col), window)):
                acc[:, col] = part
        mem.contact_scale = contact_scale(*sums, threshold=self.opt.contact_threshold)

    def band_lines(self) -> int:
        """FFT lines up to the last band's (0 without band gains)."""
        return self._lines

    def _update_window_gains(self, ctx: CampaignContext, state: CampaignState, response_change: np.ndarray,
                             error_lines: Optional[list], target_lines: Optional[np.ndarray],
                             band_channel_sums: Optional[list] = None) -> None:
        """``window_gains``: the next step's window gains from the accepted pair (:mod:`.windowgain`).

        The planned first step's pair (along Z r, like the initial playout) first measures the
        rig's nonlinearity index from spectra already taken: the response change's (the gain
        measurement's, a look-up), the initial error's (``error_lines``, the gain measurement's
        own) and the target's (``target_lines``, shared with the contact windows), Y0 = R - E0.
        Every pair, on a rig where some channel's index reaches ``nonlinearity_threshold``,
        gives the window gains (the first pair's in ``first_window_gain_range``), a channel at
        a time (no record-sized copy of the error). Elsewhere the next step has none.
        """
        mem = state.memory
        mem.window_gain = mem.band_channel_gain = None
        band = self.band
        if band is None:                                  # no band gains (or local ones)
            return
        assert state.response is not None
        n, m = response_change.shape
        if mem.planned and self.opt.window_gains:         # a channel at a time: no record-sized spectra
            lines = self.band_lines()
            change = MEMO.get(response_change, lines)          # the gain measurement's, not copied
            known = _columns(error_lines) if error_lines and target_lines is not None else None
            index = np.zeros(m)
            for c in range(m):
                if known is not None:
                    assert target_lines is not None
                    initial = target_lines[:, c] - known[c]
                    known[c] = None
                else:
                    initial = np.fft.rfft(state.response[:, c])[:lines]
                dy = change[:lines, c] if change is not None else np.fft.rfft(response_change[:, c])[:lines]
                shape = mem.shape_lines[:, c:c + 1] if mem.shape_lines is not None else None
                index[c] = nonlinearity_index(initial[:, None], (initial + dy)[:, None], band, shape)[0]
            if error_lines:
                error_lines.clear()
            mem.nonlinearity = index
        if not self.gives_window_gains(state):
            return
        window = window_length(self.opt.window_gain_s, ctx.sample_rate)
        cross, power, energy = (np.zeros((n // window, m)) for _ in range(3))
        error = ctx.tracking_error(state.response)
        for c in range(m):
            col = slice(c, c + 1)
            cross[:, col], power[:, col], energy[:, col] = gain_window_sums(error.columns(col),
                                                                            response_change[:, col], window)
        lo, hi = self.opt.first_window_gain_range if mem.planned else self.opt.window_gain_range
        mem.window_gain = window_gains(cross, power, lo=lo, hi=hi)
        if self.opt.channel_gains:
            lo, hi = self.opt.channel_gain_range
            scale, mem.channel_ratio = channel_gains(cross.sum(axis=0), power.sum(axis=0), energy.sum(axis=0),
                                                     ctx.weights, None if mem.planned else mem.channel_ratio,
                                                     lo=lo, hi=hi, min_coherence=self.opt.channel_coherence)
            mem.window_gain *= scale[None, :]
        if self.opt.band_channel_gains:
            self._update_band_channel_gains(ctx, state, response_change, band_channel_sums)

    def _update_band_channel_gains(self, ctx: CampaignContext, state: CampaignState,
                                   response_change: np.ndarray, known: Optional[list] = None) -> None:
        """``band_channel_gains``: the ratio of :func:`.windowgain.channel_gains` per gain band and
        response channel, used from the second pair on where it is on the same side of 1 as the
        previous pair's. Its sums are the gain measurement's (``known``, taken from the spectra
        it transformed anyway), else made from the pair's spectra a channel at a time (the
        response change's from the gain measurement when it is still known)."""
        mem = state.memory
        assert self.band is not None and state.response is not None
        lines, m = self.band_lines(), response_change.shape[1]
        nb = int(self.band.max()) + 1
        if known is not None and len(known) == 3 and known[0].shape == (nb, m):
            sums = list(known)
        else:
            sums = [np.zeros((nb, m)) for _ in range(3)]
            change = MEMO.get(response_change, lines)
            error = ctx.tracking_error(state.response)
            for c in range(m):
                e = np.fft.rfft(np.asarray(error.columns(slice(c, c + 1)))[:, 0])[:lines]
                dy = change[:lines, c] if change is not None else np.fft.rfft(response_change[:, c])[:lines]
                for acc, part in zip(sums, band_sums(e[:, None], dy[:, None], self.band)):
                    acc[:, c] = part[:, 0]
        lo, hi = self.opt.channel_gain_range
        previous = np.ones((nb, m)) if mem.planned else mem.band_channel_ratio
        scale, mem.band_channel_ratio = channel_gains(*sums, ctx.weights, previous, lo=lo, hi=hi,
                                                      min_coherence=self.opt.channel_coherence)
        mem.band_channel_gain = scale if np.any(scale != 1.0) else None

    def band_scale(self, mem: StrategyMemory) -> Optional[tuple[np.ndarray, np.ndarray]]:
        """The band channel gains in force, as ``search_direction``'s ``band_scale`` (None: none)."""
        if not self.opt.band_channel_gains or self.band is None or mem.band_channel_gain is None:
            return None
        return self.band, mem.band_channel_gain
