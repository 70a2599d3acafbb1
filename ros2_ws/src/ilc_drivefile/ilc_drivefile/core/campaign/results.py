"""What a campaign produces and tells as it goes: playouts, iteration records, the result, observers."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from ..frf import FrfEstimate
from .config import CampaignConfig
from .state import PURPOSES, CampaignState


def playouts_total(playouts: dict[str, int]) -> int:
    """Every playout except identification: the count by which methods are compared."""
    return int(sum(v for k, v in playouts.items() if k != "identification"))


@dataclass
class Playout:
    """One drive played on the rig and its response (both samples x channels, as played).

    ``purpose`` is final when observers see it: an iteration playout the safeguard rejected
    has purpose ``rejected``.
    """

    purpose: str
    iteration: int
    drive: np.ndarray
    response: np.ndarray
    seconds: float


@dataclass
class IterationRecord:
    """The state after the response y_k of an accepted iteration (k = 0 is the initial drive).

    ``drive`` is the drive as played, with its tapered lead-in and lead-out (what a rig
    controller must play); ``response`` is the target section only. Both are set on the record
    an observer's ``iteration_done`` receives; in ``CampaignResult.iterations`` they are kept
    only for the last iteration (or for all with ``run_campaign(..., keep_histories=True)``),
    so a long campaign's memory does not grow with its iterations.
    """

    iteration: int
    rms_error_pct: np.ndarray
    gain: float
    accepted: bool
    playouts: dict[str, int]
    drive: Optional[np.ndarray] = None
    response: Optional[np.ndarray] = None
    signoff: Optional[dict[str, Any]] = None     # what every sign-off criterion gave (.signoff.evaluate)

    @property
    def max_rms_error_pct(self) -> float:
        return float(np.max(self.rms_error_pct))

    @property
    def playouts_total(self) -> int:
        return playouts_total(self.playouts)


@dataclass(frozen=True)
class Failure:
    """Why a campaign ended early: ``kind`` is ``rig`` (the rig failed, tripped, returned NaN or
    a wrong shape), ``output`` (an observer could not write) or ``stopped`` (asked to stop)."""

    kind: str
    message: str


@dataclass
class CampaignResult:
    """The outcome of :func:`run_campaign`: every iteration's figures and the final drive."""

    config: CampaignConfig
    sample_rate: float
    iterations: list[IterationRecord] = field(default_factory=list)
    playouts: dict[str, int] = field(default_factory=lambda: {p: 0 for p in PURPOSES})
    estimate: Optional[FrfEstimate] = None
    converged: bool = False
    stop_reason: str = ""
    failure: Optional[Failure] = None
    final_drive: Optional[np.ndarray] = None      # the last accepted drive, as played
    final_response: Optional[np.ndarray] = None   # its response, target section
    limited: list[dict[str, Any]] = field(default_factory=list)   # steps projected onto the rig's limits
    limits: Optional[dict[str, Any]] = None       # where the final drive sits at its limits (:func:`.runner.limits_report`)

    @property
    def failed(self) -> bool:
        return self.failure is not None

    @property
    def total_playouts(self) -> int:
        """Every playout except identification (initial, estimating, iteration, rejected)."""
        return playouts_total(self.playouts)

    @property
    def converged_at(self) -> Optional[int]:
        """The first iteration k where every sign-off criterion held (every channel below its
        tolerance, and the damage and peak bands if set), or None."""
        tol = self.config.tolerance_pct
        return next((r.iteration for r in self.iterations
                     if (r.signoff["held"] if r.signoff is not None else bool(np.all(r.rms_error_pct < tol)))), None)


class Observer:
    """Hooks the runner calls as the campaign goes (all optional no-ops).

    Order for one playout: ``playout_started`` -> (the rig plays) -> ``playout_done`` (purpose
    final) -> ``playout_rejected`` if the safeguard rejected it -> ``iteration_done`` if it was
    an accepted iteration -> ``checkpoint`` with the campaign state after it.
    """

    def playout_started(self, purpose: str, iteration: int, drive: np.ndarray) -> None: ...

    def playout_done(self, playout: Playout) -> None: ...

    def playout_rejected(self, playout: Playout) -> None:
        """An iteration playout that the safeguard rejected (counted as 'rejected')."""

    def identification_done(self, estimate: FrfEstimate) -> None: ...

    def iteration_done(self, record: IterationRecord, converged: bool) -> None: ...

    def checkpoint(self, state: CampaignState) -> None:
        """The campaign state after a playout: enough to continue exactly from here."""

    def step_limited(self, purpose: str, iteration: int, limit: Any, channel: str) -> None:
        """A step was scaled back (``limit.scale``) to keep a ``limit.kind`` limit of ``channel``."""


class Observers(Observer):
    """Fan-out of the hooks to several observers, in order.

    An observer may be any object: only the hooks it defines are called (duck typing), so
    an object with just ``iteration_done`` is a valid observer.
    """

    def __init__(self, *observers: Optional[object]) -> None:
        self.observers = [o for o in observers if o is not None]

    def _call(self, hook: str, *args: object) -> None:
        for o in self.observers:
            fn = getattr(o, hook, None)
            if fn is not None:
                fn(*args)

    def playout_started(self, purpose: str, iteration: int, drive: np.ndarray) -> None:
        self._call("playout_started", purpose, iteration, drive)

    def playout_done(self, playout: Playout) -> None:
        self._call("playout_done", playout)

    def playout_rejected(self, playout: Playout) -> None:
        self._call("playout_rejected", playout)

    def identification_done(self, estimate: FrfEstimate) -> None:
        self._call("identification_done", estimate)

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        self._call("iteration_done", record, converged)

    def checkpoint(self, state: CampaignState) -> None:
        self._call("checkpoint", state)

    def step_limited(self, purpose: str, iteration: int, limit: Any, channel: str) -> None:
        self._call("step_limited", purpose, iteration, limit, channel)
