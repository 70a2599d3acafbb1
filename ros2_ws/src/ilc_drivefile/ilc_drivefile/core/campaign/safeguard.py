"""The QNILC safeguard: a step that increases the error is rejected, replayed, and backtracked.

After a played step the total error (eq 10's norm, channels relative) is compared with the
error before it. A step that increased it is rejected (counted ``rejected``): it is replayed
first with the gains the rejected playout itself measured (eq 26 on the played pair); a
further rejection halves the step along the same direction (Armijo backtracking), the first
halving playing the classical step ``fallback_gain`` x Z e where the gain rule has one (the
learned phases dropped: the model's own direction descends whenever its phase is within 90
degrees of the rig's); only a step halved ``max_halvings`` times that still increases the
error ends the campaign ("no descent"). Without ``backtrack`` the campaign stops after three
plays of one step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..stepgains import positive
from .checks import check, is_int
from .context import CampaignContext
from .gainrules import GlobalGain
from .state import CampaignState
from .stepmemory import StepMemory

#: plays of one step without backtracking
MAX_PLAYS_PER_STEP = 3


@dataclass(frozen=True)
class SafeguardOptions:
    """The safeguard's options.

    Parameters
    ----------
    enabled : bool
        Reject a step that increases the total error (else every step is accepted).
    backtrack : bool
        After a rejected step that its own hindsight gain could not rescue, halve the step
        instead of stopping.
    max_halvings : int
        ``backtrack``: how often a step may be halved (0..20).
    """

    enabled: bool = True
    backtrack: bool = False
    max_halvings: int = 4

    def __post_init__(self) -> None:
        check("qnilc.safeguard.max_halvings", is_int(self.max_halvings) and 0 <= self.max_halvings <= 20,
              self.max_halvings)
        check("qnilc.safeguard.backtrack", self.enabled or not self.backtrack, self.backtrack,
              "needs the safeguard enabled: only a rejected step is backtracked")


class Safeguard:
    """Accepting or rejecting a played step, and what is played after a rejection."""

    def __init__(self, options: SafeguardOptions, gains: GlobalGain) -> None:
        self.opt = options
        self.gains = gains

    def accepts(self, ctx: CampaignContext, response: np.ndarray, step: StepMemory) -> bool:
        """Whether the step that gave ``response`` is accepted: it did not increase the total error."""
        return not self.opt.enabled or ctx.total_error(response) <= step.err_old

    def after_rejection(self, state: CampaignState, step: StepMemory, hindsight: np.ndarray) -> bool:
        """Set the gains of the next play of the rejected step, or finish the campaign (module
        docstring). True when the next play is the classical fallback step (its direction is then
        Z e of the error as measured, without the shapers')."""
        assert step.gains is not None and step.equiv is not None
        usable = bool(np.any(positive(hindsight)))
        if usable and (step.attempts == 1 or (not self.opt.backtrack and step.attempts < MAX_PLAYS_PER_STEP)):
            step.equiv = step.equiv * hindsight / np.where(positive(step.gains), step.gains, 1.0)
            step.gains = hindsight
            return False
        if not self.opt.backtrack:
            step.pending = ""
            state.finish("safeguard: the rejected steps all increased the error")
            return False
        fallback = self.gains.fallback(step.gains) if np.iscomplexobj(step.gains) else None
        if step.halvings >= self.opt.max_halvings:
            step.pending = ""
            what = (f"the classical step {float(np.real(fallback.flat[0])):g} Z e, halved {step.halvings - 1} times"
                    if fallback is not None and step.halvings > 0
                    else f"the step along Z e, halved {step.halvings} times")
            state.finish(f"no descent: {what}, still increased the error")
            return False
        step.halvings += 1
        if step.halvings == 1 and fallback is not None:
            step.gains, step.equiv = fallback, step.equiv - step.gains + fallback   # the classical step, phases dropped
            return True
        step.gains, step.equiv = 0.5 * step.gains, 0.5 * step.equiv
        return False
