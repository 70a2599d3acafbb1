"""Checking configuration values: the one-line CampaignError and the checks every option uses.

Every option dataclass of the campaign (``CampaignConfig``, the QNILC parts' options) checks
its values when it is made, with these helpers, so a bad configuration is refused before
anything is played, in one line that names the field (``qnilc.window-gains.range: ...``).
"""
from __future__ import annotations

import math
from enum import Enum
from typing import Any

import numpy as np


class CampaignError(ValueError):
    """A campaign cannot start: bad configuration or target (one line naming the field)."""


def plain(value: Any) -> str:
    """A value as a user typed it: plain numbers (never ``np.float64(...)``), quoted strings."""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return repr(int(value))
    if isinstance(value, (tuple, list, np.ndarray)):
        return "[" + ", ".join(plain(v) for v in value) + "]"
    return repr(value)


def check(name: str, ok: bool, value: Any, why: str = "") -> None:
    """CampaignError ``name: invalid value V`` (and ``why``) unless ``ok``."""
    if not ok:
        raise CampaignError(f"{name}: invalid value {plain(value)}" + (f" ({why})" if why else ""))


def finite(x: Any) -> bool:
    """Whether ``x`` is a finite real number (bools are not numbers here)."""
    if isinstance(x, bool):
        return False
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def enum_value(cls: type[Enum], name: str, value: Any) -> Any:
    """``cls(value)``, or CampaignError naming ``name`` and the allowed values."""
    try:
        return cls(value)
    except ValueError:
        allowed = ", ".join(str(m.value) for m in cls)  # type: ignore[attr-defined]
        raise CampaignError(f"{name}: must be one of {allowed}, got {plain(value)}") from None


def fraction_range(name: str, value: Any, *, around_one: bool = False) -> tuple[float, float]:
    """A (lo, hi) pair as floats: ``around_one``: 0 < lo <= 1 <= hi (a range of gains or scales);
    else 0 <= lo < hi <= 1 (a range of fractions). CampaignError naming ``name`` otherwise."""
    ok = isinstance(value, (tuple, list)) and len(value) == 2 and all(map(finite, value))
    if ok:
        lo, hi = float(value[0]), float(value[1])
        ok = (0 < lo <= 1 <= hi) if around_one else (0 <= lo < hi <= 1)
    check(name, ok, value, "0 < lo <= 1 <= hi" if around_one else "0 <= lo < hi <= 1")
    return float(value[0]), float(value[1])
