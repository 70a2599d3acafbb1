"""What the QNILC step carries from one playout to the next: its phase, direction, gains and plan.

One slot (``"step"``) of the campaign state's memory (:class:`~.state.StrategyMemory`); the
error shapers keep their own slots. ``pending`` says where the step is: "" (the next step
starts from the last accepted iteration), "estimating" (an estimating playout is due),
"begin" (its gains are measured, the step is due) or "step" (a step is due: the first play
or the replay of a rejected one). Arrays are records (samples x channels) or gains.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class StepMemory:
    """The step in progress and what the next one starts from (see the module docstring)."""

    pending: str = ""
    direction: Optional[np.ndarray] = None     # d of the step in progress (drive samples x channels)
    gains: Optional[np.ndarray] = None         # gains the step plays
    equiv: Optional[np.ndarray] = None         # the same expressed along Z e (reported)
    lam: float = 0.0                           # estimating step in flight (eq 22's lambda)
    err_old: float = 0.0                       # total error before the step
    attempts: int = 0                          # plays of the current step so far
    halvings: int = 0                          # times the current step was halved (backtracking)
    plan_direction: Optional[np.ndarray] = None  # the planned first step (from the initial playout)
    plan_gains: Optional[np.ndarray] = None
    plan_equiv: Optional[np.ndarray] = None
    prior: Optional[np.ndarray] = None         # gains for the next direction (hindsight)
    e0_total: float = 0.0                      # total error of the initial playout
    planned: bool = False                      # the step in progress is the planned first one (along Z r)
    shaped: str = ""                           # the error shapers that scaled this step's error, comma-separated
    fallback: bool = False                     # the step in progress plays the classical fallback
    classical: bool = False                    # the last accepted step was the classical fallback: so is the next

    def shaped_by(self, name: str) -> bool:
        """Whether the error shaper ``name`` scaled the step in progress's error."""
        return name in self.shaped.split(",")
