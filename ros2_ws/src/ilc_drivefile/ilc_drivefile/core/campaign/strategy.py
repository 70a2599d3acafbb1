"""The interface every update strategy implements, and the classical offline ILC (eq 3).

A strategy is a small state machine over :class:`~.state.CampaignState`: the runner asks it
for the next playout (:meth:`UpdateStrategy.next_playout`), plays it on the rig and hands the
response back (:meth:`UpdateStrategy.on_response`), which says what the playout was
(estimating, an accepted iteration, a rejected one). All the strategy remembers between two
playouts lives in ``state.memory``, so a campaign can be checkpointed after any playout and
continued exactly.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Protocol

import numpy as np

from .context import CampaignContext
from .limitedchannels import blocked_direction, limited_channels_memory
from .state import CampaignState


@dataclass(frozen=True)
class PlayoutRequest:
    """A drive the strategy wants played: ``purpose`` "estimating" or "iteration", for iteration k."""

    purpose: str
    iteration: int
    drive: np.ndarray
    scale: float = 1.0      # < 1: the step was scaled back to keep the drive inside the rig's limits


@dataclass(frozen=True)
class Outcome:
    """What a playout turned out to be: ``purpose`` "estimating", "iteration" or "rejected".

    For an accepted iteration (``accepted``) the strategy has moved ``state.drive``,
    ``state.response`` and ``state.iteration`` on; ``gain`` is the gain reported for it.
    """

    purpose: str
    accepted: bool = False
    gain: float = float("nan")


class UpdateStrategy(Protocol):
    """One way of turning the last accepted iteration into the next drive."""

    name: str

    def start(self, ctx: CampaignContext, state: CampaignState, from_rest: bool = True) -> None:
        """Called once, after the initial playout (k = 0) was accepted; ``from_rest``: it was level Z r."""

    def next_playout(self, ctx: CampaignContext, state: CampaignState) -> Optional[PlayoutRequest]:
        """The next drive to play, or None after ``state.finish(reason)`` when there is no descent."""

    def rescale(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                scale: float) -> PlayoutRequest:
        """``request`` with its step from ``state.drive`` scaled by ``scale`` (0 < scale < 1)."""

    def on_response(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                    response: np.ndarray) -> Outcome:
        """Take the response of ``request``; update ``state``; say what the playout was."""


class ClassicalStrategy:
    """Classical offline ILC: u_{k+1} = u_k + alpha Z e_k with a fixed gain (eq 3)."""

    name = "classical"

    def __init__(self, gain: float) -> None:
        self.gain = float(gain)

    def start(self, ctx: CampaignContext, state: CampaignState, from_rest: bool = True) -> None:
        return None

    def rescale(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                scale: float) -> PlayoutRequest:
        return scaled_request(state, request, scale)

    def next_playout(self, ctx: CampaignContext, state: CampaignState) -> Optional[PlayoutRequest]:
        assert state.drive is not None and state.response is not None and state.impedance is not None
        d = blocked_direction(state.impedance.apply, ctx.error(state.response), limited_channels_memory(state))
        u = state.drive + self.gain * d * ctx.taper[:, None]          # eq 3 (the free drives' part as in .limitedchannels)
        return PlayoutRequest("iteration", state.iteration + 1, u)

    def on_response(self, ctx: CampaignContext, state: CampaignState, request: PlayoutRequest,
                    response: np.ndarray) -> Outcome:
        state.drive, state.response, state.iteration = request.drive, response, request.iteration
        return Outcome("iteration", accepted=True, gain=self.gain * request.scale)


def scaled_request(state: CampaignState, request: PlayoutRequest, scale: float) -> PlayoutRequest:
    """The request whose step u - u_k is scaled by ``scale`` (the step from rest when no u_k)."""
    base = state.drive if state.drive is not None else np.zeros_like(request.drive)
    return PlayoutRequest(request.purpose, request.iteration, base + scale * (request.drive - base),
                          scale=request.scale * scale)
