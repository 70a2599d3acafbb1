"""Keeping every drive inside the rig's limits before it is played.

A drive the strategy proposes is u = u_k + delta. If it would cross a drive limit, or if its
response predicted through the identified FRF, y_k + G delta (eq 1, linear about the last
playout), would cross a response limit, the step is scaled back: the largest s in [0, 1]
with every sample inside the limits is found in closed form (the constraint is linear in s).

At full-vehicle scale (24 channels x 30 min) a record is 177 MB, so the guard works in
chunks of samples: a drive (or predicted response) whose every sample is inside the limits
is passed after one pass of peaks; the closed form is evaluated only when a limit can bind.
G is applied on the record's lines straight from the FRF lines (interpolated per FRF
interval, :func:`~ilc_drivefile.core.frf.interpolated_matvec`): G is never stored on the
record's lines.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..frf import FrfEstimate, interpolated_matvec
from ..ilc import RecordDifference
from ..spectra import inband_spectrum, record_from_lines

#: limits are met with this relative margin, so rounding never lands a sample on the wrong side
LIMIT_MARGIN = 1e-6
#: samples per chunk of the limit checks
CHUNK_ROWS = 65536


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


def largest_scale(current: Optional[np.ndarray], step: np.ndarray, limits: np.ndarray) -> tuple[float, int, int]:
    """Largest s in [0, 1] with |current + s step| <= limits on every sample and channel.

    Returns (s, channel, sample) of the binding constraint (channel -1 when s = 1). A sample
    already outside its limit and moving further out gives s = 0. ``current`` None is zero.
    Chunked over samples; the binding constraint is the first minimum in sample order.
    """
    lim = np.asarray(limits, dtype=np.float64)[None, :] * (1.0 - LIMIT_MARGIN)
    best, where = np.inf, (-1, -1)
    for a in range(0, step.shape[0], CHUNK_ROWS):
        st = step[a:a + CHUNK_ROWS]
        cur = current[a:a + CHUNK_ROWS] if current is not None else np.zeros_like(st)
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(st > 0, (lim - cur) / np.where(st > 0, st, 1.0), np.inf)
            down = np.where(st < 0, (lim + cur) / np.where(st < 0, -st, 1.0), np.inf)
        bound = np.minimum(up, down)
        k = int(np.argmin(bound))
        if bound.flat[k] < best:
            best = float(bound.flat[k])
            i, c = np.unravel_index(k, bound.shape)
            where = (int(c), int(a + i))
    if best >= 1.0:
        return 1.0, -1, -1
    return max(best, 0.0), where[0], where[1]


def within(limits: np.ndarray, x: np.ndarray, y: Optional[np.ndarray] = None) -> bool:
    """Whether every sample of x (+ y) is inside ``limits`` with the margin (chunked peaks).

    True implies :func:`largest_scale` gives 1 for the step to x (+ y).
    """
    lim = np.asarray(limits, dtype=np.float64) * (1.0 - LIMIT_MARGIN)
    for a in range(0, x.shape[0], CHUNK_ROWS):
        v = x[a:a + CHUNK_ROWS] if y is None else x[a:a + CHUNK_ROWS] + y[a:a + CHUNK_ROWS]
        if np.any(np.max(np.abs(v), axis=0) > lim):
            return False
    return True


class LimitGuard:
    """Scales proposed drives back into the rig's drive limits and predicted response limits."""

    def __init__(self, drive_limits: Optional[np.ndarray], response_limits: Optional[np.ndarray]) -> None:
        self.drive_limits = _limits(drive_limits)
        self.response_limits = _limits(response_limits)
        self._frf: Optional[tuple[np.ndarray, np.ndarray, np.ndarray]] = None   # FRF freqs, lines, record freqs

    @property
    def needs_estimate(self) -> bool:
        """Response limits are known but the FRF to predict the response is not yet."""
        return self.response_limits is not None and self._frf is None

    def use_estimate(self, estimate: FrfEstimate, sample_rate: float, num_samples: int,
                     band: tuple[float, float]) -> None:
        """G (eq 1) on the record's lines up to the band's upper edge (zero above), for the prediction."""
        freqs = np.fft.rfftfreq(int(num_samples), 1.0 / float(sample_rate))
        stored = int(np.searchsorted(freqs, band[1], side="right"))
        inband = (estimate.freqs >= 0) & (estimate.freqs <= band[1])
        self._frf = (estimate.freqs[inband], np.ascontiguousarray(estimate.frf[inband]), freqs[:stored])

    def predicted_step(self, step: "np.ndarray | RecordDifference") -> np.ndarray:
        """G delta for a drive step delta (samples x drives): IFFT(G(f) FFT(delta)) on the record lines."""
        assert self._frf is not None
        f_frf, frf, f_rec = self._frf
        spec = inband_spectrum(step, f_rec.size)
        return record_from_lines(interpolated_matvec(f_frf, frf, f_rec, spec), step.shape[0])

    def check(self, drive_now: np.ndarray, drive_next: np.ndarray,
              response_now: Optional[np.ndarray]) -> LimitScale:
        """The scale for the step from ``drive_now`` to ``drive_next`` (``response_now``: y_k, None at rest)."""
        best = LimitScale(1.0)
        n_drive = drive_next.shape[1]
        if self.drive_limits is not None and self.drive_limits.size == n_drive:
            if not within(self.drive_limits, drive_next):
                s, c, i = largest_scale(drive_now, drive_next - drive_now, self.drive_limits)
                if s < best.scale:
                    best = LimitScale(s, "drive", c, i)
        if (self.response_limits is not None and self._frf is not None
                and self.response_limits.size == self._frf[1].shape[1]):
            predicted = self.predicted_step(RecordDifference(drive_next, drive_now))   # no record-sized step
            if not within(self.response_limits, predicted, response_now):
                s, c, i = largest_scale(response_now, predicted, self.response_limits)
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
