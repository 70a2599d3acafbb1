"""The interface of a QNILC error shaper, a part of the step between the error and Z.

A shaper acts at up to three points of the step (:mod:`..qnilc`):

* :meth:`Shaper.plan` — once, on the planned first step made from the initial playout (it may
  add to that step's direction);
* :meth:`Shaper.correct` — on every played pair, before its gains are measured (it may change
  the pair's response change, e.g. take a drift out of it);
* :meth:`Shaper.anticipate` — what the last accepted drive would answer at the next playout, the
  error a step must beat to be accepted (a drifting rig's answer moves between playouts);
* :meth:`Shaper.shape` — on every later step, on the error the direction d = Z e is made from
  (scaled per window and channel in place, or given a scale per band and channel);
* :meth:`Shaper.learn` — after every accepted step, from the played pair: what it does on
  the next error.

Its options are a frozen dataclass of its own (checked when made; ``requires`` says what else
the method must have for it to act), and what it remembers between playouts is a dataclass in
its own slot of the checkpointed state (``state.memory.slot(name, Memory)``). Shapers are
applied in the method's order; an earlier one may leave a note on the pair for a later one
(``pair.notes``), which the later one's ``requires`` names.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Optional

import numpy as np

from ..context import CampaignContext
from ..gainrules import GlobalGain
from ..pair import FirstStep, Pair, ShapedError
from ..state import CampaignState


@dataclass(frozen=True)
class ShaperOptions:
    """Base of every shaper's options: ``part`` names the shaper (its slot and its key in a preset)."""

    part: ClassVar[str] = ""
    #: what the shaper needs of the method: "band-gains", "initial-estimate", or another part's name
    requires: ClassVar[tuple[str, ...]] = ()


@dataclass
class NoMemory:
    """A shaper that remembers nothing."""


class Shaper:
    """Base of the error shapers (see the module docstring)."""

    Memory: ClassVar[type] = NoMemory

    def __init__(self, options: Any, ctx: CampaignContext, gains: GlobalGain) -> None:
        self.opt = options
        self.name = options.part
        self.gains = gains

    def memory(self, state: CampaignState) -> Any:
        """This shaper's slot of the state's memory."""
        return state.memory.slot(self.name, self.Memory)

    def plan(self, ctx: CampaignContext, state: CampaignState, first: FirstStep) -> None:
        """The planned first step (from the initial pair) is being made."""

    def correct(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        """A played pair, before its gains are measured (``state`` still at its start)."""

    def anticipate(self, response: np.ndarray, state: CampaignState) -> np.ndarray:
        """What the last accepted drive would answer at the next playout (the safeguard's reference)."""
        return response

    def shape(self, error: ShapedError, ctx: CampaignContext, state: CampaignState) -> bool:
        """Scale the next step's error; True if this shaper changed it."""
        return False

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        """An accepted step's pair (``state`` still at its start): what to do on the next error."""


def band_count(gains: GlobalGain) -> Optional[int]:
    """The number of gain bands (None for a gain without bands)."""
    idx = gains.band_index
    return None if idx is None else int(idx.max(initial=-1)) + 1
