"""The QNILC method's options: one typed dataclass per part, composed and checked together.

A method (:class:`QnilcOptions`) is its parts, in the order a step runs through them:

* ``schedule`` (:class:`ScheduleOptions`) — when the gains are measured: by an estimating
  playout (eq 22) before every step, or in hindsight from the last step's pair;
* ``model`` (:class:`ModelOptions`) — the impedance Z_k: the identified one, or updated with
  Broyden's method after every step (eq 19);
* ``shapers`` — the ordered error shapers (:mod:`.shapers`), each with its own options;
* ``gains`` — the step gain rule (:mod:`.gainrules`): one real gain or a complex gain per band;
* ``safeguard`` (:mod:`.safeguard`) — rejecting a step that increased the error, and after it.

Every part checks its own values; :class:`QnilcOptions` refuses a combination in which a part
would silently do nothing (a shaper that needs band gains without them, one that needs another
part the method does not have), each with one line naming the field (:class:`~.checks.CampaignError`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from typing import Any

from .checks import CampaignError, check, enum_value, finite
from .gainrules import AnyGainOptions, BandGainOptions, GlobalGainOptions
from .safeguard import SafeguardOptions
from .shapers import SHAPERS, ShaperOptions


class StepMode(str, Enum):
    """QNILC estimating step lambda (eq 22): fixed, or scaled with the error (IV-C's remark)."""

    FIXED = "fixed"
    ERROR_SCALED = "error-scaled"


class Estimating(str, Enum):
    """When QNILC plays an estimating playout (eq 22) before a step.

    ``always`` (the paper); ``adaptive``: skip it while the last step's hindsight gain
    confirms the gain used; ``hindsight``: never, play the last step's hindsight gain (the
    safeguard backs it).
    """

    ALWAYS = "always"
    ADAPTIVE = "adaptive"
    HINDSIGHT = "hindsight"


@dataclass(frozen=True)
class ScheduleOptions:
    """When a step's gains are measured.

    Parameters
    ----------
    estimating : Estimating
        See :class:`Estimating`.
    step : float
        Estimating step lambda of eq 22 (0 < lambda <= 1).
    step_mode : StepMode
        ``fixed`` lambda, or ``error-scaled``: lambda_k = min(1, lambda ||e_0|| / ||e_k||).
    adaptive_tolerance : float
        ``adaptive``: skip the estimating playout while |alpha*/alpha - 1| is below this.
    initial_estimate : bool
        The initial 10 % playout is the first estimating playout (along Z r from rest): the
        first step plays the gains it measured (the gain rule's ``initial_trust``) without an
        estimating playout of its own.
    """

    estimating: Estimating = Estimating.ALWAYS
    step: float = 0.1
    step_mode: StepMode = StepMode.FIXED
    adaptive_tolerance: float = 0.25
    initial_estimate: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "estimating", enum_value(Estimating, "qnilc.schedule.estimating", self.estimating))
        object.__setattr__(self, "step_mode", enum_value(StepMode, "qnilc.schedule.step_mode", self.step_mode))
        check("step", finite(self.step) and 0 < self.step <= 1, self.step)
        check("qnilc.schedule.adaptive_tolerance", finite(self.adaptive_tolerance) and self.adaptive_tolerance > 0,
              self.adaptive_tolerance)


@dataclass(frozen=True)
class ModelOptions:
    """The impedance Z_k a step's direction d = Z_k e is made with.

    Parameters
    ----------
    broyden : bool
        Update Z with Broyden's method (eq 19) after every played step.
    min_energy : float
        Skip lines whose drive-step energy is below this fraction of the largest line's (0..1).
    trust : float
        Skip lines where |s - Z dy| > trust |s| (noise, nonlinear products); inf = none skipped.
    """

    broyden: bool = True
    min_energy: float = 1e-4
    trust: float = math.inf

    def __post_init__(self) -> None:
        check("qnilc.model.min_energy", finite(self.min_energy) and 0 <= self.min_energy < 1, self.min_energy)
        check("qnilc.model.trust", isinstance(self.trust, (int, float)) and not isinstance(self.trust, bool)
              and self.trust > 0, self.trust)


@dataclass(frozen=True)
class QnilcOptions:
    """A QNILC method: its parts and their options (module docstring)."""

    schedule: ScheduleOptions = field(default_factory=ScheduleOptions)
    model: ModelOptions = field(default_factory=ModelOptions)
    shapers: tuple[ShaperOptions, ...] = ()
    gains: AnyGainOptions = field(default_factory=GlobalGainOptions)
    safeguard: SafeguardOptions = field(default_factory=SafeguardOptions)

    def __post_init__(self) -> None:
        for name, cls in (("schedule", ScheduleOptions), ("model", ModelOptions), ("safeguard", SafeguardOptions)):
            if not isinstance(getattr(self, name), cls):
                raise CampaignError(f"qnilc.{name}: expected {cls.__name__}, got {type(getattr(self, name)).__name__}")
        if not isinstance(self.gains, (GlobalGainOptions, BandGainOptions)):
            raise CampaignError(f"qnilc.gains: expected GlobalGainOptions or BandGainOptions, "
                                f"got {type(self.gains).__name__}")
        object.__setattr__(self, "shapers", tuple(self.shapers))
        for s in self.shapers:
            if not isinstance(s, ShaperOptions) or s.part not in SHAPERS:
                raise CampaignError(f"qnilc.shapers: {type(s).__name__} is not an error shaper's options")
        self._check_combination()

    def _check_combination(self) -> None:
        """Refuse a part that would do nothing in this method (one line naming it)."""
        have = {"band-gains": isinstance(self.gains, BandGainOptions),
                "initial-estimate": self.schedule.initial_estimate}
        seen: set[str] = set()
        for s in self.shapers:
            if s.part in seen:
                raise CampaignError(f"qnilc.{s.part}: given twice")
            for need in s.requires:
                ok = have.get(need, need in seen)
                if not ok:
                    what = {"band-gains": "band gains (qnilc.gains: BandGainOptions)",
                            "initial-estimate": "the initial playout as first estimate "
                                                "(qnilc.schedule.initial_estimate)"}.get(need, f"{need} before it")
                    raise CampaignError(f"qnilc.{s.part}: needs {what}")
            seen.add(s.part)
        g = self.gains
        if g.initial_trust != 1.0 and not self.schedule.initial_estimate:
            raise CampaignError("qnilc.gains.initial_trust: acts only with qnilc.schedule.initial_estimate")

    def part(self, name: str) -> ShaperOptions | None:
        """The options of shaper ``name`` in this method, or None."""
        return next((s for s in self.shapers if s.part == name), None)

    def without(self, name: str) -> "QnilcOptions":
        """This method without shaper ``name`` (and without the shapers that need it)."""
        kept: list[ShaperOptions] = []
        dropped = {name}
        for s in self.shapers:
            if s.part in dropped or dropped & set(s.requires):
                dropped.add(s.part)
            else:
                kept.append(s)
        return replace(self, shapers=tuple(kept))

    @property
    def step(self) -> float:
        """The estimating step lambda (eq 22)."""
        return self.schedule.step

    def as_dict(self) -> dict[str, Any]:
        """Plain values (enums as strings, shapers as a list of dicts with their ``part``)."""
        return {"schedule": _plain_fields(self.schedule), "model": _plain_fields(self.model),
                "shapers": [{"part": s.part, **_plain_fields(s)} for s in self.shapers],
                "gains": {"rule": type(self.gains).rule, **_plain_fields(self.gains)},
                "safeguard": _plain_fields(self.safeguard)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "QnilcOptions":
        """The inverse of :meth:`as_dict` (CampaignError naming the field if it is not one)."""
        try:
            gains = dict(values["gains"])
            rule = gains.pop("rule", "global")
            gain_cls = {"global": GlobalGainOptions, "band": BandGainOptions}[rule]
            shapers = []
            for s in values.get("shapers", []):
                s = dict(s)
                shapers.append(SHAPERS[s.pop("part")][0](**_tuples(s)))
            return cls(schedule=ScheduleOptions(**values["schedule"]), model=ModelOptions(**values["model"]),
                       shapers=tuple(shapers), gains=gain_cls(**_tuples(gains)),
                       safeguard=SafeguardOptions(**values["safeguard"]))
        except (KeyError, TypeError) as exc:
            raise CampaignError(f"qnilc: not a QNILC method's options ({type(exc).__name__}: {exc})") from None


def _plain_fields(obj: Any) -> dict[str, Any]:
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = v.value if isinstance(v, Enum) else (list(v) if isinstance(v, tuple) else v)
    return out


def _tuples(values: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
