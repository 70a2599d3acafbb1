"""QNILC (paper section IV) as an update strategy: one step as a short pipeline of parts.

From the accepted iteration (u_k, y_k) a step runs through the parts of its
:class:`~.qnilcoptions.QnilcOptions`, in this order:

1. **shapers** scale the error e_k = r - y_k before Z (:mod:`.shapers`, in the method's order);
2. **direction** d = Z_k e (eqs 13-14), tapered at the record ends;
3. **gains** (:mod:`.gainrules`): measured by an estimating playout u_k + lambda d (eqs 22-26),
   or (``schedule``) the gains the last step measured in hindsight; the first step's from the
   initial 10 % playout, a step from rest along Z r (planned in :meth:`QnilcStrategy.start`,
   where shapers may add to it);
4. the step u_{k+1} = u_k + alpha d is played; **safeguard** (:mod:`.safeguard`): a step that
   increased the total error is rejected and replayed or backtracked;
5. **learn**: Broyden's update of Z from the played pair (``model``, eq 19), the next gains in
   hindsight, and every shaper from the accepted pair.

Everything a step carries between playouts is in the state's memory: the step's own slot
(:class:`~.stepmemory.StepMemory`) and one slot per shaper, so a campaign can be checkpointed
after any playout and continued exactly. The spectra of a played pair are made once, by the
:class:`~.pair.Pair` every part of that step shares.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..ilc import RecordDifference
from ..stepgains import clip_gains, positive
from .context import CampaignContext
from .gainrules import make_gain_rule
from .limitedchannels import blocked_direction, limited_channels_memory
from .pair import FirstStep, Pair, ShapedError
from .qnilcoptions import Estimating, QnilcOptions, StepMode
from .safeguard import Safeguard
from .shapers import SHAPERS
from .state import CampaignState
from .stepmemory import StepMemory
from .strategy import Outcome, PlayoutRequest, scaled_request


class QnilcStrategy:
    """The QNILC update with the parts of ``options`` (see the module docstring)."""

    name = "qnilc"

    def __init__(self, options: QnilcOptions, ctx: CampaignContext) -> None:
        self.opt = options
        self.gains = make_gain_rule(options.gains, ctx)
        self.safeguard = Safeguard(options.safeguard, self.gains)
        self.shapers = [SHAPERS[o.part][1](o, ctx, self.gains) for o in options.shapers]

    # -- the pipeline ----------------------------------------------------------------------
    def next_playout(self, ctx: CampaignContext, state: CampaignState) -> Optional[PlayoutRequest]:
        step = self.step_memory(state)
        if step.pending:                                   # a step under way (also after a resume)
            return self._pending_request(state, step)
        assert state.response is not None
        expected = state.response
        for shaper in self.shapers:                        # what the last drive would answer next
            expected = shaper.anticipate(expected, state)
        step.err_old, step.attempts, step.halvings = ctx.total_error(expected), 0, 0
        del expected
        if step.plan_direction is not None:               # the first step, planned from the initial playout
            step.direction, step.gains, step.equiv = step.plan_direction, step.plan_gains, step.plan_equiv
            step.plan_direction = step.plan_gains = step.plan_equiv = None
            step.planned, step.shaped = True, ""
        elif step.classical and step.prior is not None and self.gains.fallback(step.prior) is not None:
            # the last step's shaped direction gave no descent where the classical step along the
            # error as measured did: steps stay classical (halved when rejected) until one is rejected
            step.direction = self._direction(ctx, state, ShapedError(ctx.error(state.response)))
            step.gains = step.equiv = self.gains.fallback(step.prior)
            step.planned, step.shaped, step.fallback = False, "", True
            step.attempts, step.halvings = 1, 1          # a rejection halves it (no hindsight replay)
        else:
            step.fallback = False
            error = ShapedError(ctx.error(state.response))
            step.shaped = ",".join(s.name for s in self.shapers if s.shape(error, ctx, state))    # 1. shapers
            step.direction = self._direction(ctx, state, error)                                   # 2. direction
            step.planned = False
            if step.prior is None:                                                                # 3. gains
                return self._estimating(state, step)
            step.gains = step.equiv = step.prior
        return self._begin(state, step)

    def on_response(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                    response: np.ndarray) -> Outcome:
        step = self.step_memory(state)
        assert state.response is not None and state.drive is not None
        pair = Pair(ctx, ctx.tracking_error(state.response), response - state.response, self.gains.lines,
                    planned=step.planned, played=step.gains, shaped=tuple(filter(None, step.shaped.split(","))))
        for shaper in self.shapers:
            shaper.correct(pair, ctx, state)
        if request.purpose == "estimating":                # eqs 25-26
            step.gains = step.equiv = self.gains.measure(pair, np.array([step.lam]))[0]
            step.pending = "begin"
            return Outcome("estimating")
        assert step.gains is not None and step.equiv is not None
        hindsight, coherence = self.gains.measure(pair, step.gains)
        step.attempts += 1
        accepted = self.safeguard.accepts(ctx, response, step)                                    # 4. safeguard
        self._learn_model(state, RecordDifference(request.drive, state.drive), pair)              # 5. learn: eq 19
        if not accepted:
            if self.safeguard.after_rejection(state, step, hindsight):
                step.fallback = True
                if step.shaped:
                    # the classical fallback steps along Z e of the error as measured: a shaped direction
                    # that its own gains could not make descend is not the one to halve
                    step.direction = self._direction(ctx, state, ShapedError(ctx.error(state.response)))
                    step.shaped = ""
            elif step.fallback and step.classical:
                step.classical = step.fallback = False     # a classical step rejected: the next one is shaped again
            return Outcome("rejected")
        gain = float(np.mean(np.abs(step.equiv)))
        step.prior = self._next_gains(step, hindsight, coherence)
        step.classical = step.fallback
        for shaper in self.shapers:
            shaper.learn(pair, ctx, state)
        tangent = pair.notes.get("tangent_scale")
        if tangent is not None and step.prior is not None and np.size(step.prior) == np.size(tangent):
            step.prior = step.prior * np.reshape(tangent, np.shape(step.prior))      # the gate: chord to tangent
        state.drive, state.response, state.iteration = request.drive, response, request.iteration
        step.pending, step.direction = "", None
        return Outcome("iteration", accepted=True, gain=gain)

    def start(self, ctx: CampaignContext, state: CampaignState, from_rest: bool = True) -> None:
        """u0 = level Z r was an estimating step along d0 = Z r from rest: its gains plan the first step.

        Not when the campaign started from a given drive (``from_rest`` False).
        """
        assert state.drive is not None and state.response is not None and state.impedance is not None
        step = self.step_memory(state)
        step.e0_total = ctx.total_error(state.response)
        if not self.opt.schedule.initial_estimate or not from_rest:
            return
        level = ctx.initial_level
        target = ctx.target_ext
        pair = Pair(ctx, target, state.response, self.gains.lines, planned=True, initial=True)
        z = state.impedance
        d0 = z.apply_spectrum(ctx.target_lines(z.lines.shape[0])) * ctx.taper[:, None]      # d0 = Z r
        alpha, measured = self.gains.measure_initial(pair, level)
        first = FirstStep(pair, d0, clip_gains(alpha - level, self.gains.opt.max_gain), alpha, measured)
        for shaper in self.shapers:
            shaper.plan(ctx, state, first)
        del target, pair
        self._learn_model(state, state.drive, None, response=state.response)
        step.plan_direction, step.plan_gains, step.plan_equiv = first.direction, first.gains, first.equivalent

    # -- the parts' glue --------------------------------------------------------------------
    @staticmethod
    def memory_types(options: QnilcOptions) -> dict[str, type]:
        """The memory slots a strategy with ``options`` keeps: slot name -> its dataclass."""
        return {"step": StepMemory, **{o.part: SHAPERS[o.part][1].Memory for o in options.shapers}}

    def step_memory(self, state: CampaignState) -> StepMemory:
        return state.memory.slot("step", StepMemory)

    def bind(self, state: CampaignState) -> None:
        """Check (and convert) every memory slot this strategy uses, e.g. after a checkpoint was read."""
        self.step_memory(state)
        for shaper in self.shapers:
            shaper.memory(state)

    def _direction(self, ctx: CampaignContext, state: CampaignState, error: ShapedError) -> np.ndarray:
        """d = Z e (eqs 13-14) of the shaped error, tapered; where drive limits bind, the free drives'
        part without the limited responses' error (:mod:`.limitedchannels`)."""
        z = state.impedance
        assert z is not None
        scale = error.band_scale
        apply = z.apply if scale is None else (lambda x: z.apply(x, scale))
        return blocked_direction(apply, error.samples, limited_channels_memory(state)) * ctx.taper[:, None]

    def _learn_model(self, state: CampaignState, drive_step: "np.ndarray | RecordDifference",
                     pair: Optional[Pair], response: Optional[np.ndarray] = None) -> None:
        """Broyden's update of Z (eq 19) from a played drive step and its response change."""
        model = self.opt.model
        if not model.broyden:
            return
        assert state.impedance is not None
        lines = state.impedance.lines.shape[0]
        state.impedance.broyden_update(drive_step, pair.change if pair is not None else response,
                                       min_relative_energy=model.min_energy, max_relative_correction=model.trust,
                                       response_lines=pair.change_lines(lines) if pair is not None else None)

    def _next_gains(self, step: StepMemory, hindsight: np.ndarray,
                    coherence: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """The next step's gains in hindsight (None: the next step measures its own)."""
        assert step.gains is not None and step.equiv is not None
        schedule = self.opt.schedule
        ratio = hindsight / np.where(positive(step.gains), step.gains, np.inf)
        confirmed = bool(np.all(np.abs(ratio - 1.0) < schedule.adaptive_tolerance))
        if not (schedule.estimating is Estimating.HINDSIGHT
                or (schedule.estimating is Estimating.ADAPTIVE and confirmed)):
            return None
        return self.gains.next_gains(step.equiv * ratio, coherence)

    def _estimating(self, state: CampaignState, step: StepMemory) -> PlayoutRequest:
        """An estimating playout u_k + lambda d (eq 22), lambda scaled with the error where asked."""
        schedule = self.opt.schedule
        lam = schedule.step
        if schedule.step_mode is StepMode.ERROR_SCALED:
            lam = min(1.0, schedule.step * np.sqrt(step.e0_total / step.err_old))
        step.pending, step.lam = "estimating", float(lam)
        return self._pending_request(state, step)

    def _pending_request(self, state: CampaignState, step: StepMemory) -> Optional[PlayoutRequest]:
        assert state.drive is not None and step.direction is not None
        if step.pending == "estimating":
            return PlayoutRequest("estimating", state.iteration + 1, state.drive + step.lam * step.direction)
        if step.pending == "begin":
            return self._begin(state, step)
        assert step.gains is not None
        return PlayoutRequest("iteration", state.iteration + 1, state.drive + self.gains.apply(step.direction, step.gains))

    def _begin(self, state: CampaignState, step: StepMemory) -> Optional[PlayoutRequest]:
        assert step.gains is not None
        if not np.any(positive(step.gains)):
            step.pending = ""
            state.finish("no descent: the estimated gain is zero")
            return None
        step.pending = "step"
        return self._pending_request(state, step)

    def rescale(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                scale: float) -> PlayoutRequest:
        """A step kept inside the rig's limits: the gains (or lambda) it plays shrink with it."""
        step = self.step_memory(state)
        if request.purpose == "estimating":
            step.lam *= scale
        else:
            assert step.gains is not None and step.equiv is not None
            step.gains, step.equiv = step.gains * scale, step.equiv * scale
        return scaled_request(state, request, scale)
