"""Multisecant QNILC: the recent playouts' measured response changes as a local model.

Broyden's update (eq 19) corrects the impedance one FFT line at a time. On a nonlinear rig
the response change of a step is not diagonal in frequency (a bump stop or friction modulates
the rig's stiffness along the record, so a step on one line answers on others) and the
per-line secants disagree with the model by more than the trust region admits: the lines
are skipped and the slow channel crawls at a fixed rate per iteration whatever the gain.

The whole-record pairs (s_i, dy_i) of the last ``secant_memory`` playouts (accepted or
rejected, s_i = u - u_base, dy_i = y - y_base) are exact measurements of the rig's response
to those drive changes at the working level. The step from (u_k, e_k) is

    c = argmin ||e_k - DY c||^2 + mu ||c||^2          (weighted as eq 10's norm)
    s = S c + alpha Z (e_k - DY c)                     (eq 14 on the remainder)

the multisecant (Anderson, type-II Broyden) step: the part of the error that the measured
responses span is corrected with the measured inverse S DY^+, the rest with the impedance
(eqs 13-14) and the gain alpha the last step measured in hindsight (eq 26 on the remainder:
alpha_new = alpha <r_dy, r_e> / <r_dy, r_dy>, r_dy = dy - DY c the response change the
secants did not predict, r_e = e_k - DY c). With no pairs it is the ``fast`` step. The ridge
weight ``mu`` (``secant_ridge`` times the mean column energy) keeps c bounded when recent
steps are nearly parallel. Rejected steps are backtracked as in :mod:`.qnilc`.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..ilc import search_direction, weighted_inner
from .config import QnilcOptions
from .context import CampaignContext
from .qnilc import QnilcStrategy
from .state import CampaignState
from .strategy import Outcome, PlayoutRequest


def secant_coefficients(error: np.ndarray, dys: np.ndarray, weights: np.ndarray, ridge: float) -> np.ndarray:
    """c = argmin ||e - sum_i c_i dy_i||^2 + mu ||c||^2 (weighted inner products), mu = ridge x mean <dy_i, dy_i>."""
    m = dys.shape[0]
    gram = np.empty((m, m))
    rhs = np.empty(m)
    for i in range(m):
        rhs[i] = weighted_inner(dys[i], error, weights)
        for j in range(i, m):
            gram[i, j] = gram[j, i] = weighted_inner(dys[i], dys[j], weights)
    mu = ridge * float(np.trace(gram)) / m
    if not mu > 0:
        return np.zeros(m)
    return np.linalg.solve(gram + mu * np.eye(m), rhs)


class SecantStrategy(QnilcStrategy):
    """QNILC with the multisecant step (module docstring); the ``fast`` schedule otherwise."""

    name = "qnilc"

    def __init__(self, options: QnilcOptions, ctx: CampaignContext) -> None:
        super().__init__(options, ctx)
        self.memory_size = int(options.secant_memory)
        self.ridge = float(options.secant_ridge)

    # -- the secant pairs ----------------------------------------------------------------
    def _push(self, state: CampaignState, s: np.ndarray, dy: np.ndarray) -> None:
        mem = state.memory
        if mem.sec_s is None or mem.sec_dy is None:
            mem.sec_s, mem.sec_dy = s[None], dy[None]
        else:
            mem.sec_s = np.concatenate([mem.sec_s, s[None]])[-self.memory_size:]
            mem.sec_dy = np.concatenate([mem.sec_dy, dy[None]])[-self.memory_size:]

    def _rebase(self, state: CampaignState, s: np.ndarray, dy: np.ndarray) -> None:
        """Pairs about u_k become pairs about u_{k+1} = u_k + s: s_i - s, dy_i - dy; then (s, dy) itself.

        The pair (-s, -dy) is the step back, so (s_i - s, dy_i - dy) are exact differences of
        playouts about the new base.
        """
        mem = state.memory
        if mem.sec_s is not None and mem.sec_dy is not None:
            mem.sec_s, mem.sec_dy = mem.sec_s - s[None], mem.sec_dy - dy[None]
        self._push(state, -s, -dy)

    def start(self, ctx: CampaignContext, state: CampaignState, from_rest: bool = True) -> None:
        super().start(ctx, state, from_rest)
        if from_rest and self.memory_size > 0:
            assert state.drive is not None and state.response is not None
            self._push(state, -state.drive, -state.response)     # the pair rest -> u0, about u0

    # -- the step --------------------------------------------------------------------------
    def next_playout(self, ctx: CampaignContext, state: CampaignState) -> Optional[PlayoutRequest]:
        mem = state.memory
        if mem.pending or mem.plan_direction is not None or mem.prior is None or mem.sec_dy is None:
            return super().next_playout(ctx, state)
        assert state.drive is not None and state.response is not None and state.impedance is not None
        assert mem.sec_s is not None
        mem.err_old = ctx.total_error(state.response)
        mem.attempts = mem.halvings = 0
        e = ctx.error(state.response)
        c = secant_coefficients(e, mem.sec_dy, ctx.weights, self.ridge)
        remainder = e - np.tensordot(c, mem.sec_dy, axes=1)
        alpha = float(mem.prior[0])
        step = np.tensordot(c, mem.sec_s, axes=1) + alpha * search_direction(state.impedance, remainder) \
            * ctx.taper[:, None]
        mem.direction, mem.gains, mem.equiv, mem.coef = step, np.ones(1), np.array([alpha]), c
        return self._begin_step(state)

    def on_response(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                    response: np.ndarray) -> Outcome:
        if request.purpose == "estimating":
            return super().on_response(ctx, state, request, response)
        mem = state.memory
        assert state.drive is not None and state.response is not None
        s, dy = request.drive - state.drive, response - state.response
        coef = mem.coef
        sec_dy = mem.sec_dy
        scale = 1.0 if mem.gains is None else float(mem.gains[0])       # < 1 after a rejection or a limit
        alpha_played = None if mem.equiv is None else float(mem.equiv[0])
        outcome = super().on_response(ctx, state, request, response)
        if self.memory_size <= 0:
            return outcome
        if not outcome.accepted:
            self._push(state, s, dy)                   # a rejected play is a pair about u_k too
            return outcome
        if coef is not None and sec_dy is not None and sec_dy.shape[0] == coef.shape[0] and alpha_played:
            mem.prior = self._remainder_gain(ctx, s, dy, scale * coef, sec_dy, alpha_played, response)
        mem.coef = None
        self._rebase(state, s, dy)
        return outcome

    def _remainder_gain(self, ctx: CampaignContext, s: np.ndarray, dy: np.ndarray, coef: np.ndarray,
                        sec_dy: np.ndarray, alpha: float, response: np.ndarray) -> np.ndarray:
        """The gain the Z part of the step should have had (eq 26 on the remainder), clipped."""
        predicted = np.tensordot(coef, sec_dy, axes=1)
        e_old = ctx.error(response) + dy                                  # e_k = e_{k+1} + dy
        r_dy, r_e = dy - predicted, e_old - predicted
        den = weighted_inner(r_dy, r_dy, ctx.weights)
        if not den > 0:
            return np.array([alpha])
        beta = weighted_inner(r_dy, r_e, ctx.weights) / den
        return np.clip(np.array([alpha * beta]), 0.0, self.opt.max_gain)
