"""Sign-off criteria: when a drive file is good enough, besides eq 39's RMS error.

Test engineers sign a drive file off on more than one relative RMS error for all channels:

* a tolerance per channel (eq 39 evaluated per channel i against ``channel_tolerance_pct[i]``;
  empty: ``tolerance_pct`` for every channel) — a channel that matters less may be looser;
* the rainflow pseudo-damage ratio per channel (:func:`~ilc_drivefile.core.damage.damage_ratio`,
  Basquin slope ``damage_slope``) inside ``damage_ratio_band`` = (lo, hi) — the fatigue
  content the test puts into the specimen;
* the peak ratio per channel, max |y_i| / max |r_i|, inside ``peak_ratio_band`` — the extreme
  loads.

The campaign stops when every criterion that is set holds (:func:`evaluate`); the result of
every criterion is kept per iteration so the summary can say which held.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from ..damage import damage_ratio


class SignOffError(ValueError):
    """A bad sign-off setting (one line naming the field)."""


def _band(name: str, value: Any) -> Optional[tuple[float, float]]:
    if value is None or len(value) == 0:
        return None
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise SignOffError(f"{name}: expected [lo, hi] or empty, got {list(value)!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= 1.0 <= hi):
        raise SignOffError(f"{name}: expected 0 < lo <= 1 <= hi, got [{lo:g}, {hi:g}]")
    return lo, hi


@dataclass(frozen=True)
class SignOff:
    """The sign-off criteria of a campaign besides the common ``tolerance_pct`` (module docstring).

    Parameters
    ----------
    channel_tolerance_pct : tuple of float
        Eq 39 tolerance per channel, %; empty = ``tolerance_pct`` for every channel.
    damage_ratio_band : (float, float) or None
        Pseudo-damage ratio response/target per channel must lie in [lo, hi].
    peak_ratio_band : (float, float) or None
        max |y| / max |r| per channel must lie in [lo, hi].
    damage_slope : float
        Basquin slope m of the pseudo-damage.
    """

    channel_tolerance_pct: tuple[float, ...] = ()
    damage_ratio_band: Optional[tuple[float, float]] = None
    peak_ratio_band: Optional[tuple[float, float]] = None
    damage_slope: float = 5.0

    def __post_init__(self) -> None:
        tol = tuple(float(v) for v in (self.channel_tolerance_pct or ()))
        if not all(math.isfinite(v) and 0 < v <= 100 for v in tol):
            raise SignOffError(f"channel_tolerance_pct: every value must be in (0, 100], got {list(tol)!r}")
        object.__setattr__(self, "channel_tolerance_pct", tol)
        object.__setattr__(self, "damage_ratio_band", _band("damage_ratio_band", self.damage_ratio_band))
        object.__setattr__(self, "peak_ratio_band", _band("peak_ratio_band", self.peak_ratio_band))
        if not (math.isfinite(self.damage_slope) and self.damage_slope > 0):
            raise SignOffError(f"damage_slope: must be a positive number, got {self.damage_slope!r}")

    def tolerances(self, tolerance_pct: float, channels: int) -> np.ndarray:
        """The eq 39 tolerance of every channel; SignOffError if the per-channel list does not fit."""
        if not self.channel_tolerance_pct:
            return np.full(channels, float(tolerance_pct))
        if len(self.channel_tolerance_pct) != channels:
            raise SignOffError(f"channel_tolerance_pct: {len(self.channel_tolerance_pct)} values for "
                               f"{channels} channels")
        return np.asarray(self.channel_tolerance_pct, dtype=np.float64)

    def as_dict(self) -> dict[str, Any]:
        return {"channel_tolerance_pct": list(self.channel_tolerance_pct),
                "damage_ratio_band": None if self.damage_ratio_band is None else list(self.damage_ratio_band),
                "peak_ratio_band": None if self.peak_ratio_band is None else list(self.peak_ratio_band),
                "damage_slope": self.damage_slope}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "SignOff":
        return cls(**values)


def peak_ratio(response: np.ndarray, target: np.ndarray) -> np.ndarray:
    """max |y_i| / max |r_i| per channel (NaN for an all-zero target channel)."""
    peak_r = np.max(np.abs(target), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(peak_r > 0, np.max(np.abs(response), axis=0) / peak_r, np.nan)


def _in_band(values: np.ndarray, band: Sequence[float]) -> list[bool]:
    return [bool(np.isfinite(v) and band[0] <= v <= band[1]) for v in values]


def evaluate(signoff: SignOff, tolerance_pct: float, target: np.ndarray, response: np.ndarray,
             rms_error_pct: np.ndarray) -> dict[str, Any]:
    """Every criterion on one iteration (target section, samples x channels): what held.

    Returns a JSON-able dict: ``held`` (all criteria that are set hold), ``rms`` (eq 39 below
    the channel's tolerance, per channel) with ``tolerance_pct`` per channel, and for a set band
    ``damage_ratio``/``damage`` and ``peak_ratio``/``peak`` (values and held per channel).
    """
    tol = signoff.tolerances(tolerance_pct, target.shape[1])
    rms = [bool(e < t) for e, t in zip(np.asarray(rms_error_pct), tol)]
    out: dict[str, Any] = {"rms": rms, "tolerance_pct": tol.tolist()}
    held = all(rms)
    if signoff.damage_ratio_band is not None:
        ratio = damage_ratio(response, target, signoff.damage_slope)
        out["damage_ratio"] = [float(v) for v in ratio]
        out["damage"] = _in_band(ratio, signoff.damage_ratio_band)
        held = held and all(out["damage"])
    if signoff.peak_ratio_band is not None:
        ratio = peak_ratio(response, target)
        out["peak_ratio"] = [float(v) for v in ratio]
        out["peak"] = _in_band(ratio, signoff.peak_ratio_band)
        held = held and all(out["peak"])
    out["held"] = bool(held)
    return out
