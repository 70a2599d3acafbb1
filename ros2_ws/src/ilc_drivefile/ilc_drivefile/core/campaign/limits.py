"""Keeping every drive inside the rig's limits before it is played.

A drive the strategy proposes is u = u_k + delta. If it would cross a drive limit, or if its
response predicted through the identified FRF, y_k + G delta (eq 1, linear about the last
playout), would cross a response limit, the step is scaled back: the largest s in [0, 1]
with every sample inside the limits is found in closed form (the constraint is linear in s).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..frf import FrfEstimate, interpolate_lines
from ..ilc import apply_lines

#: limits are met with this relative margin, so rounding never lands a sample on the wrong side
LIMIT_MARGIN = 1e-6


@dataclass(frozen=True)
class LimitScale:
    """The step scale that keeps a drive inside the limits, and which limit set it."""

    scale: float            # 1.0: the step is inside every limit
    kind: str = ""          # "drive" or "response" (predicted) when scale < 1
    channel: int = -1       # index of the binding channel
    sample: int = -1        # where it binds

    @property
    def limited(self) -> bool:
        return self.scale < 1.0


def largest_scale(current: np.ndarray, step: np.ndarray, limits: np.ndarray) -> tuple[float, int, int]:
    """Largest s in [0, 1] with |current + s step| <= limits on every sample and channel.

    Returns (s, channel, sample) of the binding constraint (channel -1 when s = 1). A sample
    already outside its limit gives s = 0.
    """
    lim = np.asarray(limits, dtype=np.float64)[None, :] * (1.0 - LIMIT_MARGIN)
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(step > 0, (lim - current) / np.where(step > 0, step, 1.0), np.inf)
        down = np.where(step < 0, (lim + current) / np.where(step < 0, -step, 1.0), np.inf)
    bound = np.minimum(up, down)
    i, c = np.unravel_index(int(np.argmin(bound)), bound.shape)
    s = float(bound[i, c])
    if s >= 1.0:
        return 1.0, -1, -1
    return max(s, 0.0), int(c), int(i)


class LimitGuard:
    """Scales proposed drives back into the rig's drive limits and predicted response limits."""

    def __init__(self, drive_limits: Optional[np.ndarray], response_limits: Optional[np.ndarray]) -> None:
        self.drive_limits = _limits(drive_limits)
        self.response_limits = _limits(response_limits)
        self._frf_lines: Optional[np.ndarray] = None

    @property
    def needs_estimate(self) -> bool:
        """Response limits are known but the FRF to predict the response is not yet."""
        return self.response_limits is not None and self._frf_lines is None

    def use_estimate(self, estimate: FrfEstimate, sample_rate: float, num_samples: int,
                     band: tuple[float, float]) -> None:
        """G on the record's lines up to the band's upper edge (zero above), for the prediction."""
        freqs = np.fft.rfftfreq(int(num_samples), 1.0 / float(sample_rate))
        stored = int(np.searchsorted(freqs, band[1], side="right"))
        inband = (estimate.freqs >= 0) & (estimate.freqs <= band[1])
        self._frf_lines = interpolate_lines(estimate.freqs[inband], estimate.frf[inband], freqs[:stored])

    def check(self, drive_now: np.ndarray, drive_next: np.ndarray,
              response_now: Optional[np.ndarray]) -> LimitScale:
        """The scale for the step from ``drive_now`` to ``drive_next`` (``response_now``: y_k, None at rest)."""
        step = drive_next - drive_now
        best = LimitScale(1.0)
        if self.drive_limits is not None and self.drive_limits.size == step.shape[1]:
            s, c, i = largest_scale(drive_now, step, self.drive_limits)
            if s < best.scale:
                best = LimitScale(s, "drive", c, i)
        if (self.response_limits is not None and self._frf_lines is not None
                and self.response_limits.size == self._frf_lines.shape[1]):
            predicted_step = apply_lines(self._frf_lines, step)
            y0 = response_now if response_now is not None else np.zeros_like(predicted_step)
            s, c, i = largest_scale(y0, predicted_step, self.response_limits)
            if s < best.scale:
                best = LimitScale(s, "response", c, i)
        return best


def _limits(values: Optional[np.ndarray]) -> Optional[np.ndarray]:
    if values is None:
        return None
    arr = np.asarray(values, dtype=np.float64).ravel()
    if arr.size == 0 or not np.all(np.isfinite(arr) & (arr > 0)):
        return None
    return arr
