"""The one explicit campaign state: the phase, the last accepted drive and response, the
FRF estimate and the impedance, the update strategy's memory, the playout counters, the RNG
state and the iteration history — everything a campaign needs to continue exactly where it
stopped. Its checkpoint file is :mod:`.checkpoint`.
"""
from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from typing import Any, Optional, TypeVar

import numpy as np

from ..frf import FrfEstimate
from ..impedance import Impedance

T = TypeVar("T")
#: the purposes a playout is counted under ("rejected": an iteration the safeguard rejected)
PURPOSES = ("identification", "initial", "estimating", "iteration", "rejected")
PHASES = ("identify", "initial", "iterate", "done")


class StrategyMemory:
    """What an update strategy carries from one playout to the next, in named slots.

    Each part of a strategy keeps its own slot (a dataclass of arrays, numbers, flags and
    strings: the QNILC step's :class:`~.stepmemory.StepMemory`, each error shaper's memory);
    the classical update keeps none. :meth:`slot` gives a part its slot, made on first use; a
    slot read from a checkpoint is a plain dict until its part asks for it, and is then checked
    against the part's dataclass (ValueError naming the field otherwise).
    """

    def __init__(self, slots: Optional[dict[str, Any]] = None) -> None:
        self.slots: dict[str, Any] = dict(slots or {})

    def slot(self, name: str, cls: type[T]) -> T:
        """The slot ``name`` as a ``cls`` (a dataclass with defaults for every field)."""
        value = self.slots.get(name)
        if isinstance(value, cls):
            return value
        if value is None:
            value = cls()
        elif isinstance(value, dict):
            value = _slot_from_dict(name, cls, value)
        else:
            raise ValueError(f"memory.{name}: holds a {type(value).__name__}, expected {cls.__name__}")
        self.slots[name] = value
        return value

    def as_dicts(self) -> dict[str, dict[str, Any]]:
        """Every slot as a plain dict of its fields (what a checkpoint stores)."""
        return {name: ({g.name: getattr(v, g.name) for g in fields(v)} if is_dataclass(v) else dict(v))
                for name, v in self.slots.items()}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StrategyMemory):
            return NotImplemented
        a, b = self.as_dicts(), other.as_dicts()
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)

    def __repr__(self) -> str:
        return f"StrategyMemory({sorted(self.slots)})"


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if a.keys() != b.keys():
        return False
    for k, v in a.items():
        w = b[k]
        if isinstance(v, np.ndarray) or isinstance(w, np.ndarray):
            if not (isinstance(v, np.ndarray) and isinstance(w, np.ndarray) and v.shape == w.shape
                    and np.array_equal(v, w)):
                return False
        elif v != w:
            return False
    return True


def _slot_from_dict(name: str, cls: type[T], values: dict[str, Any]) -> T:
    """A slot as read from a checkpoint, checked field by field against its dataclass."""
    known = {f.name: f for f in fields(cls)}    # type: ignore[arg-type]
    for key, v in values.items():
        f = known.get(key)
        if f is None:
            raise ValueError(f"memory.{name}.{key}: not a field of {cls.__name__}")
        default = f.default if f.default is not MISSING else None
        if v is None:
            continue
        if default is None:
            ok = isinstance(v, np.ndarray)
        elif isinstance(default, bool):
            ok = isinstance(v, (bool, np.bool_))
        elif isinstance(default, (int, float)):
            ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
        elif isinstance(default, str):
            ok = isinstance(v, str)
        else:
            ok = isinstance(v, np.ndarray)
        if not ok:
            raise ValueError(f"memory.{name}.{key}: {type(v).__name__} {v!r:.40}, expected the type of {default!r}")
        if isinstance(v, np.ndarray) and np.issubdtype(v.dtype, np.number) and not np.all(np.isfinite(v)):
            raise ValueError(f"memory.{name}.{key}: contains NaN or Inf")
    return cls(**values)


@dataclass
class CampaignState:
    """The campaign between two playouts (see the module docstring)."""

    phase: str = "identify"
    iteration: int = -1                        # k of the last accepted iteration (-1: none yet)
    drive: Optional[np.ndarray] = None         # u_k as played
    response: Optional[np.ndarray] = None      # y_k as played
    estimate: Optional[FrfEstimate] = None
    impedance: Optional[Impedance] = None
    playouts: dict[str, int] = field(default_factory=lambda: {p: 0 for p in PURPOSES})
    rng_state: dict[str, Any] = field(default_factory=dict)
    memory: StrategyMemory = field(default_factory=StrategyMemory)
    history: list[dict[str, Any]] = field(default_factory=list)   # per accepted iteration
    converged: bool = False
    stop_reason: str = ""

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def finish(self, reason: str) -> None:
        """Mark the campaign over with ``reason`` (kept if one is already set)."""
        self.phase = "done"
        self.stop_reason = self.stop_reason or reason


