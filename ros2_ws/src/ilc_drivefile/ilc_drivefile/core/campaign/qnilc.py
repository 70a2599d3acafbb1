"""QNILC (paper section IV) as an update strategy: estimating playout, optimal gain, Broyden.

One step from the accepted iteration (u_k, y_k):

1. direction d = Z_k e_k (eqs 13-14), tapered at the record ends;
2. gains: from an estimating playout u_k + lambda d (eqs 22-26), or without one — the
   initial 10 % playout as first estimate (``initial_estimate``; shrunk towards the model's
   gain 1 by ``initial_trust``, at most ``initial_overshoot`` times the pair's; with
   ``initial_shape`` the first step also corrects a share of the initial playout's shape error,
   :mod:`~ilc_drivefile.core.initialshape`) and afterwards the gain the last step measured in
   hindsight (``estimating`` adaptive/hindsight);
3. the step u_{k+1} = u_k + alpha d is played; with the ``safeguard`` a step that increases
   the total error is rejected (counted ``rejected``), Z learns from it (with ``broyden``), and it is replayed
   with the gain the rejected playout itself measured (at most three plays); with
   ``backtrack`` a further rejection halves the step along the same direction (with complex
   gains and ``fallback_gain``: first the classical step ``fallback_gain`` x Z e, then its
   halves), and only a step halved ``max_halvings`` times that still increases the error
   ends the campaign ("no descent");
4. Broyden's update of Z with s = u_{k+1} - u_k, dy = y_{k+1} - y_k (eq 19), where
   ``broyden`` is set (every preset but the default ``complex-band``);
5. with ``contact_scaling`` (the default): in the windows where the accepted step's response
   change was far above what it was predicted to change (a stiff stop in contact,
   :mod:`.contact`) the next step's error is scaled down before its d = Z e (item 1);
6. with ``window_gains`` (the default), on a rig whose first step showed it nonlinear: the
   next step's error is scaled per channel and window by where the accepted step overshot
   or fell short (:mod:`.windowgain`), also before Z; with ``channel_gains`` (the default)
   also per channel by its own hindsight gain relative to the pooled one where the last two
   pairs agree on its side of 1.

The gain modes (one gain, per band, per channel) are the :class:`GainRule` below; ``local``
(a gain per time window, applied to the error before Z) is :class:`~.localgain.LocalGainRule`;
items 5 and 6 are :class:`~.errorscale.ErrorScaling`.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..ilc import RecordDifference, line_matvec, search_direction
from ..initialshape import noise_power_per_line, shape_error_lines
from ..spectra import MEMO, inband_spectrum, line_power, record_from_lines
from ..stepgains import apply_gains, band_lines, gains_from_pair, trusted_gains
from .config import Estimating, GainMode, QnilcOptions, StepMode
from .context import CampaignContext
from .errorscale import ErrorScaling
from .localgain import LocalGainRule
from .state import CampaignState
from .strategy import Outcome, PlayoutRequest, scaled_request

MAX_PLAYS_PER_STEP = 3


def clip_gains(gains: np.ndarray, max_gain: float) -> np.ndarray:
    """Gains clipped to [0, max_gain]; a complex gain to |alpha| <= max_gain and Re alpha >= 0
    (a gain that would turn the step backwards is no descent)."""
    if not np.iscomplexobj(gains):
        return np.clip(gains, 0.0, max_gain)
    mag = np.abs(gains)
    g = np.where(mag > max_gain, gains * max_gain / np.maximum(mag, 1e-300), gains)
    return np.where(g.real > 0, g, 0.0)


def positive(gains: np.ndarray) -> np.ndarray:
    """Where a (real or complex) gain steps forwards."""
    return np.real(gains) > 0


class GainRule:
    """Measuring gains along a played direction (eq 26, generalised) and applying them (eq 14)."""

    def __init__(self, mode: GainMode, ctx: CampaignContext, bands: tuple[float, ...], max_gain: float,
                 complex_gain: bool = False) -> None:
        self.mode = GainMode(mode)
        self.complex_gain = bool(complex_gain) and self.mode in (GainMode.GLOBAL, GainMode.BAND)
        self.band_index = (band_lines(ctx.num_samples, ctx.sample_rate, list(bands))
                           if self.mode is GainMode.BAND else None)
        self.weights = ctx.weights
        self.max_gain = float(max_gain)

    def measure(self, error: np.ndarray, increment: np.ndarray, played: np.ndarray, trust: float = 1.0,
                max_ratio: float = np.inf) -> np.ndarray:
        """Gains along a direction from the response change ``increment`` that ``played`` x d caused,
        shrunk towards 1 by ``trust`` (:func:`~ilc_drivefile.core.stepgains.trusted_gains`), then clipped."""
        return self.measure_with_coherence(error, increment, played, trust, max_ratio)[0]

    def measure_with_coherence(self, error: np.ndarray, increment: np.ndarray, played: np.ndarray,
                               trust: float = 1.0, max_ratio: float = np.inf,
                               error_lines: Optional[list] = None,
                               band_channel_sums: Optional[list] = None) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`measure` and, for complex gains, each band's squared coherence rho_b of the
        response change with the error (``gains_from_pair(..., return_coherence=True)``); None
        for real gains. ``error_lines``, ``band_channel_sums``: see
        :func:`~ilc_drivefile.core.stepgains.gains_from_pair` (the second filled only with band gains)."""
        g, rho = self._measured(error, increment, played, error_lines, band_channel_sums)
        return clip_gains(trusted_gains(g, trust, max_ratio), self.max_gain), rho

    def measure_trusted(self, error: np.ndarray, increment: np.ndarray, played: np.ndarray, trust: float,
                        max_ratio: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
        """From one measurement of the pair: :meth:`measure` with ``trust`` and as measured (trust 1)."""
        g = self._measured(error, increment, played)[0]
        return (clip_gains(trusted_gains(g, trust, max_ratio), self.max_gain),
                clip_gains(trusted_gains(g, 1.0), self.max_gain))

    def _measured(self, error: np.ndarray, increment: np.ndarray, played: np.ndarray,
                  error_lines: Optional[list] = None,
                  band_channel_sums: Optional[list] = None) -> tuple[np.ndarray, np.ndarray | None]:
        """The gains of eq 26 on the pair as measured (unclipped, no NaN) and the coherence."""
        out = gains_from_pair(error, increment, played, self.weights, mode=self.mode.value, band_index=self.band_index,
                              complex_gain=self.complex_gain, return_coherence=self.complex_gain,
                              error_lines=error_lines if self.complex_gain else None,
                              band_channel_sums=band_channel_sums if self.mode is GainMode.BAND else None)
        g, rho = out if self.complex_gain else (out, None)
        return np.nan_to_num(g, nan=0.0), rho

    def apply(self, direction: np.ndarray, gains: np.ndarray) -> np.ndarray:
        """The drive step alpha d."""
        return apply_gains(direction, gains, mode=self.mode.value, band_index=self.band_index)

    def step(self, impedance: object, direction: np.ndarray, gains: np.ndarray) -> np.ndarray:
        """The drive step of ``gains`` along ``direction`` (d = Z e here: the impedance is not needed)."""
        return self.apply(direction, gains)


class QnilcStrategy:
    """The QNILC update with the options of :class:`~.config.QnilcOptions` (see the module docstring)."""

    name = "qnilc"

    def __init__(self, options: QnilcOptions, ctx: CampaignContext) -> None:
        self.opt = options
        self.local = options.gain_mode is GainMode.LOCAL
        self.rule: GainRule | LocalGainRule = (
            LocalGainRule(ctx, options.gain_window_s, options.max_gain, per_channel=options.local_per_channel)
            if self.local
            else GainRule(options.gain_mode, ctx, options.gain_bands, options.max_gain, options.complex_gain))
        self.scaling = ErrorScaling(options, self.rule, self.local)       # contact windows, window gains

    # -- helpers ---------------------------------------------------------------------------
    def _broyden(self, state: CampaignState, drive_step: np.ndarray, response_step: np.ndarray) -> None:
        if self.opt.broyden:
            assert state.impedance is not None
            state.impedance.broyden_update(drive_step, response_step, min_relative_energy=self.opt.broyden_min_energy,
                                           max_relative_correction=self.opt.broyden_trust)

    def _step_request(self, state: CampaignState) -> PlayoutRequest:
        mem = state.memory
        assert state.drive is not None and mem.direction is not None and mem.gains is not None
        return PlayoutRequest("iteration", state.iteration + 1,
                              state.drive + self.rule.step(state.impedance, mem.direction, mem.gains))

    def _direction(self, ctx: CampaignContext, state: CampaignState, error: np.ndarray) -> np.ndarray:
        """What a step's gains multiply: d = Z e (eqs 13-14), tapered; for local gains e itself.

        With ``window_gains`` e is first scaled by the last pair's window gains, with
        ``contact_scaling`` down in its contact windows (in place: ``error`` is the caller's
        fresh array)."""
        if self.local:
            return error
        assert state.impedance is not None
        self.scaling.apply(ctx, state.memory, error)
        return search_direction(state.impedance, error, self.scaling.band_scale(state.memory)) * ctx.taper[:, None]

    # -- the strategy interface ------------------------------------------------------------
    def start(self, ctx: CampaignContext, state: CampaignState, from_rest: bool = True) -> None:
        """u0 = level Z r was an estimating step along d0 = Z r from rest: its gain is free.

        Not when the campaign started from a given drive (``from_rest`` False).
        """
        assert state.drive is not None and state.response is not None and state.impedance is not None
        mem = state.memory
        mem.e0_total = ctx.total_error(state.response)
        if not self.opt.initial_estimate or not from_rest:
            return
        level = ctx.config.initial_level
        d0 = self._direction(ctx, state, ctx.target_ext)
        target, played = ctx.target_ext, np.array([level])
        shape = (self.opt.initial_shape > 0 and isinstance(self.rule, GainRule) and self.rule.band_index is not None
                 and self.rule.complex_gain)
        if shape:
            assert isinstance(self.rule, GainRule)
            alpha, measured = self.rule.measure_trusted(target, state.response, played, self.opt.initial_trust,
                                                        self.opt.initial_overshoot)
        else:
            alpha = self.rule.measure(target, state.response, played, trust=self.opt.initial_trust,
                                      max_ratio=self.opt.initial_overshoot)
        gains = clip_gains(alpha - level, self.opt.max_gain)
        if shape:
            d0 += self._shape_step(ctx, state, target, measured, alpha, gains)
        del target
        self._broyden(state, state.drive, state.response)
        mem.plan_direction, mem.plan_gains, mem.plan_equiv = d0, gains, alpha

    def _shape_step(self, ctx: CampaignContext, state: CampaignState, target: np.ndarray, measured: np.ndarray,
                    alpha: np.ndarray, gains: np.ndarray) -> np.ndarray:
        """``initial_shape``: the first step's share of Z e_s, the initial playout's shape error
        (:mod:`~ilc_drivefile.core.initialshape`), as a part of the planned direction: times the
        planned gains it plays ``initial_shape`` x alpha x Z e_s (alpha the first step's gain per
        band, so the shape error is corrected at the level the rig is driven with), tapered as
        every direction. Made on the in-band lines: the target's are held, the initial
        response's were just taken by the gain measurement, the floor above the band comes from
        the samples by Parseval; one record is transformed back. Its lines are kept for the
        nonlinearity index of the first pair (``memory.shape_lines``). ``target``: the played-length
        target; ``measured``: alpha_b as the initial pair measured it; ``alpha``, ``gains``: the
        first step's gains along Z r (shrunk by ``initial_trust``) and as played from u0."""
        assert state.response is not None and state.impedance is not None
        assert isinstance(self.rule, GainRule) and self.rule.band_index is not None
        level, n = ctx.config.initial_level, ctx.num_samples
        lines = self.scaling.band_lines()
        y0 = inband_spectrum(state.response, lines, memo=MEMO)                             # the measurement's
        r = ctx.target_lines(lines)
        noise = noise_power_per_line(np.sum(np.abs(y0) ** 2, axis=0), line_power(state.response), n, lines)
        e_s = shape_error_lines(r, y0, level, measured, self.rule.band_index, noise, line_power(target))
        del y0, r
        forwards = positive(gains) & (np.abs(gains) > 1e-6 * np.maximum(np.abs(alpha), 1e-300))
        ratio = np.where(forwards, self.opt.initial_shape * alpha / np.where(forwards, gains, 1.0), 0.0)
        z = state.impedance.lines
        k = min(z.shape[0], e_s.shape[0])                   # Z is zero above the control band
        band = self.rule.band_index[:k]
        d_s = line_matvec(z[:k], e_s[:k].astype(z.dtype))   # Z E_s (eqs 13-14)
        d_s *= np.where(band >= 0, ratio[np.clip(band, 0, None)], 0.0)[:, None].astype(d_s.dtype)
        state.memory.shape_lines = e_s.astype(np.complex64)
        step = record_from_lines(d_s, n)
        step *= ctx.taper[:, None]
        return step

    def rescale(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                scale: float) -> PlayoutRequest:
        """A step kept inside the rig's limits: the gains (or lambda) it plays shrink with it."""
        mem = state.memory
        if request.purpose == "estimating":
            mem.lam *= scale
        else:
            assert mem.gains is not None and mem.equiv is not None
            mem.gains, mem.equiv = mem.gains * scale, mem.equiv * scale
        return scaled_request(state, request, scale)

    def next_playout(self, ctx: CampaignContext, state: CampaignState) -> Optional[PlayoutRequest]:
        mem = state.memory
        assert state.drive is not None and state.response is not None and state.impedance is not None
        if mem.pending == "step":                         # a rejected step, replayed
            return self._step_request(state)
        if mem.pending == "estimating":                   # an estimating playout in flight at a stop
            assert mem.direction is not None
            return PlayoutRequest("estimating", state.iteration + 1, state.drive + mem.lam * mem.direction)
        if mem.pending == "begin":                        # gains measured by the estimating playout
            return self._begin_step(state)
        mem.err_old = ctx.total_error(state.response)
        mem.attempts = mem.halvings = 0
        if mem.plan_direction is not None:
            mem.direction, mem.gains, mem.equiv = mem.plan_direction, mem.plan_gains, mem.plan_equiv
            mem.plan_direction = mem.plan_gains = mem.plan_equiv = None
            mem.planned, mem.windowed = True, False
        else:
            mem.direction = self._direction(ctx, state, ctx.error(state.response))
            mem.planned, mem.windowed = False, self.opt.window_gains and mem.window_gain is not None
            if mem.prior is None:
                lam = self.opt.step
                if self.opt.step_mode is StepMode.ERROR_SCALED:
                    lam = min(1.0, self.opt.step * np.sqrt(mem.e0_total / mem.err_old))
                mem.pending, mem.lam = "estimating", float(lam)
                return PlayoutRequest("estimating", state.iteration + 1, state.drive + mem.lam * mem.direction)
            mem.gains = mem.equiv = mem.prior
        return self._begin_step(state)

    def _begin_step(self, state: CampaignState) -> Optional[PlayoutRequest]:
        mem = state.memory
        assert mem.gains is not None
        if not np.any(positive(mem.gains)):
            mem.pending = ""
            state.finish("no descent: the estimated gain is zero")
            return None
        mem.pending = "step"
        return self._step_request(state)

    def on_response(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                    response: np.ndarray) -> Outcome:
        if request.purpose == "estimating":
            return self._on_estimating(ctx, state, request, response)
        return self._on_step(ctx, state, request, response)

    def _on_estimating(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                       response: np.ndarray) -> Outcome:
        mem = state.memory
        assert state.response is not None and state.drive is not None
        e = ctx.error(state.response) if self.local else ctx.tracking_error(state.response)
        mem.gains = mem.equiv = self.rule.measure(e, response - state.response, np.array([mem.lam]))  # eqs 25-26
        if self.opt.second_secant:
            self._broyden(state, RecordDifference(request.drive, state.drive), response - state.response)
        mem.pending = "begin"
        return Outcome("estimating")

    def _on_step(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                 response: np.ndarray) -> Outcome:
        mem = state.memory
        assert state.response is not None and state.drive is not None and mem.gains is not None
        assert mem.equiv is not None
        dy = response - state.response
        e = ctx.error(state.response) if self.local else ctx.tracking_error(state.response)
        error_lines: Optional[list] = [] if self.scaling.wants_error_lines(state) else None
        band_channel_sums: Optional[list] = [] if self.scaling.wants_band_channel_sums() else None
        hindsight, coherence = self.rule.measure_with_coherence(e, dy, mem.gains, error_lines=error_lines,
                                                                band_channel_sums=band_channel_sums)
        del e                                                                        # freed before eq 19
        mem.attempts += 1
        accepted = not self.opt.safeguard or ctx.total_error(response) <= mem.err_old
        self._broyden(state, RecordDifference(request.drive, state.drive), dy)   # eq 19: learn from every step played
        if not accepted:
            self._after_rejection(state, hindsight)
            return Outcome("rejected")
        gain = float(np.mean(np.abs(mem.equiv)))
        ratio = hindsight / np.where(positive(mem.gains), mem.gains, np.inf)
        confirmed = bool(np.all(np.abs(ratio - 1.0) < self.opt.adaptive_tolerance))
        keep = (self.opt.estimating is Estimating.HINDSIGHT
                or (self.opt.estimating is Estimating.ADAPTIVE and confirmed))
        mem.prior = (self._towards_fallback(self._retry_dropped_bands(clip_gains(mem.equiv * ratio, self.opt.max_gain)),
                                            coherence) if keep else None)
        self.scaling.after_step(ctx, state, dy, error_lines, band_channel_sums)
        mem.shape_lines = None                                  # the first pair's only
        state.drive, state.response, state.iteration = request.drive, response, request.iteration
        mem.pending, mem.direction = "", None
        return Outcome("iteration", accepted=True, gain=gain)

    def _retry_dropped_bands(self, prior: np.ndarray) -> np.ndarray:
        """Complex gains with ``fallback_gain``: a band whose hindsight gain collapsed to zero
        (no descent measured in it) plays the classical gain ``fallback_gain`` on the next step.

        A band played at gain 0 measures a hindsight ratio of 0 again, so without this it would
        never be corrected again, although on a nonlinear rig its measured response change is
        often the other bands' by-products (a bump stop's low-frequency force), not its own.
        """
        if self.opt.fallback_gain <= 0 or not np.iscomplexobj(prior):
            return prior
        return np.where(positive(prior), prior, self.opt.fallback_gain).astype(prior.dtype)

    def _towards_fallback(self, prior: np.ndarray, coherence: np.ndarray | None) -> np.ndarray:
        """``coherence_shrink``: the next gain w_b x hindsight + (1 - w_b) x ``fallback_gain``.

        rho_b, the squared coherence of the played step's response change with the error in
        band b, is the fraction of that band's error the best gain along the step would have
        removed: high (0.7-0.99 on healthy steps) the pair supports its hindsight gain, low
        (late in a campaign on a nonlinear rig, where the band's response change is mostly the
        other bands' by-products or noise) its gain and phase are noise, and the classical gain
        is the safer estimate. w_b rises linearly from 0 to 1 across ``coherence_trust``.
        """
        if not self.opt.coherence_shrink or coherence is None or self.opt.fallback_gain <= 0:
            return prior
        lo, hi = self.opt.coherence_trust
        w = np.clip((coherence - lo) / (hi - lo), 0.0, 1.0)
        return (w * prior + (1.0 - w) * self.opt.fallback_gain).astype(prior.dtype)

    def _after_rejection(self, state: CampaignState, hindsight: np.ndarray) -> None:
        """The safeguard rejected a step: replay it with the gains it measured, or backtrack.

        The first replay plays the hindsight gains of the rejected playout (eq 26 on the played
        pair). Without ``backtrack`` the campaign stops after three plays; with it, a further
        rejection halves the step along the same direction (Armijo backtracking on the total
        error), and only a step halved ``max_halvings`` times that still increases the error
        ends the campaign: along Z e no descent is measurable. With complex gains and
        ``fallback_gain`` the first halving is the classical step ``fallback_gain`` x Z e (real
        gains, the learned phases dropped) and the later ones halve that.
        """
        mem = state.memory
        assert mem.gains is not None and mem.equiv is not None
        usable = bool(np.any(positive(hindsight)))
        if usable and mem.attempts == 1:
            mem.equiv = mem.equiv * hindsight / np.where(positive(mem.gains), mem.gains, 1.0)
            mem.gains = hindsight
            return
        if not self.opt.backtrack:
            if not usable or mem.attempts >= MAX_PLAYS_PER_STEP:
                mem.pending = ""
                state.finish("safeguard: the rejected steps all increased the error")
            else:
                mem.equiv = mem.equiv * hindsight / np.where(positive(mem.gains), mem.gains, 1.0)
                mem.gains = hindsight
            return
        fallback = self.opt.fallback_gain > 0 and np.iscomplexobj(mem.gains)
        if mem.halvings >= self.opt.max_halvings:
            mem.pending = ""
            what = (f"the classical step {self.opt.fallback_gain:g} Z e, halved {mem.halvings - 1} times"
                    if fallback and mem.halvings > 0 else f"the step along Z e, halved {mem.halvings} times")
            state.finish(f"no descent: {what}, still increased the error")
            return
        mem.halvings += 1
        if mem.halvings == 1 and fallback:
            real = np.full(mem.gains.shape, self.opt.fallback_gain, dtype=mem.gains.dtype)
            mem.gains, mem.equiv = real, mem.equiv - mem.gains + real     # the classical step, phases dropped
            return
        mem.gains, mem.equiv = 0.5 * mem.gains, 0.5 * mem.equiv

