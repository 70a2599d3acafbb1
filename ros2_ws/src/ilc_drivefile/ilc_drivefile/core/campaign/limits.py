"""Keeping every drive inside the rig's limits before it is played: limits as constraints.

A drive the strategy proposes is u = u_k + delta. Where it would cross a drive limit, it is
*projected* onto the limits where and on the channels where it binds: the part beyond the limit
(nonzero on those samples only) is low-passed to twice the control band's upper edge and taken
off, pass after pass (the clip-and-filter iteration), and whatever is left after the passes (a
fraction of a per cent of the excess) is clipped: no sample past a limit is ever sent, and the
correction's spectrum lies within the band's first octave above (the drive's does not splatter,
as a clipped one's would). Everything else of the step is
played as proposed, so the campaign goes on converging everywhere the limits leave it free. The
correction is tapered with the record, so a drive still starts and ends at zero.

A response limit is kept on the response predicted through the identified FRF,
y_k + G delta (eq 1, linear about the last playout), the change G delta taken as uncertain by
:data:`RESPONSE_MARGIN` of itself: where the prediction crosses, the same
bumps are made on the predicted response and turned into a drive correction through the
impedance Z (eq 2) on the FRF's lines; if a few passes do not bring the prediction inside, the
step is scaled back as a whole (the largest s in [0, 1] with every predicted sample inside, in
closed form: the constraint is linear in s).

At full-vehicle scale (24 channels x 30 min) a record is 177 MB, so a drive whose every
sample is inside the limits is passed after one pass of peaks, and the bumps are made only
around the runs beyond a limit. Records are samples x channels.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..frf import FrfEstimate, impedance, interpolated_matvec
from ..ilc import RecordDifference
from ..spectra import inband_spectrum, record_from_lines
from .limitedchannels import free_share

#: limits are met with this relative margin, so rounding never lands a sample on the wrong side
LIMIT_MARGIN = 1e-6
#: samples per chunk of the limit checks
CHUNK_ROWS = 65536
#: the predicted response change is taken as uncertain by this share of itself: the prediction is
#: linear about the last playout through a model identified at a tenth of the drive level (measured:
#: 6 % on a peak of the benign linear rig's first step), and a response limit trips the rig
RESPONSE_MARGIN = 0.1
#: passes of a projection before the (then tiny) rest is clipped
PASSES = 24
#: passes of the response projection through Z before the step is scaled back as a whole
RESPONSE_PASSES = 4
#: the correction's low-pass spans this many periods of the band's upper edge
KERNEL_PERIODS = 8.0
#: ... and is cut at this multiple of it: the correction stays within the band's first octave above
#: (a cut at the band's edge itself flattens a crest over several periods: on the linear rig with a
#: lateral limit at the 99.5 % quantile, Fy 1.19 % against 1.14 % for the converged drive clipped by
#: hand; cut at twice the edge 1.08 %)
CUTOFF_BANDS = 2.0
#: the windows around a limited sample where the error left is the limits' (periods of the band's upper edge)
NEAR_PERIODS = 2.0


@dataclass(frozen=True)
class LimitScale:
    """How a proposed drive was kept inside the limits, and which limit bound.

    ``scale`` < 1: the step was scaled back as a whole (a predicted response limit the
    projection could not meet); ``kind`` "drive" or "response" for the first binding limit,
    ``channel`` its index; ``samples``: per kind and channel index, the samples beyond the
    limit in the proposal.
    """

    scale: float = 1.0
    kind: str = ""
    channel: int = -1
    sample: int = -1
    samples: dict[str, dict[int, int]] = field(default_factory=dict)

    @property
    def limited(self) -> bool:
        return bool(self.samples) or self.scale < 1.0


@dataclass(frozen=True)
class Projection:
    """A proposed drive kept inside the limits: ``drive`` (to play, after ``limit.scale`` is
    applied to its step by the strategy) and what bound (``limit``)."""

    drive: np.ndarray
    limit: LimitScale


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
    """Whether every sample of x (+ y) is inside ``limits`` with the margin (chunked peaks)."""
    lim = np.asarray(limits, dtype=np.float64) * (1.0 - LIMIT_MARGIN)
    for a in range(0, x.shape[0], CHUNK_ROWS):
        v = x[a:a + CHUNK_ROWS] if y is None else x[a:a + CHUNK_ROWS] + y[a:a + CHUNK_ROWS]
        if np.any(np.max(np.abs(v), axis=0) > lim):
            return False
    return True


def band_kernel(sample_rate: float, band_high: float) -> np.ndarray:
    """The correction's low-pass: a Hann-windowed sinc cut at :data:`CUTOFF_BANDS` times the band's
    upper edge (at most the Nyquist frequency), over :data:`KERNEL_PERIODS` periods of that edge,
    unit sum (a correction through it keeps its mean)."""
    fs, f_hi = float(sample_rate), float(band_high)
    cut = min(CUTOFF_BANDS * f_hi, 0.5 * fs)
    half = max(2, int(np.ceil(0.5 * KERNEL_PERIODS * fs / f_hi)))
    k = np.arange(-half, half + 1)
    h = np.sinc(2.0 * cut / fs * k) * (0.5 + 0.5 * np.cos(np.pi * k / (half + 1)))
    return h / h.sum()


def project_channels(x: np.ndarray, limits: np.ndarray, taper: np.ndarray, kernel: np.ndarray,
                     passes: int = PASSES) -> tuple[np.ndarray, dict[int, int]]:
    """``x`` (samples x channels) projected inside +-``limits`` per channel (module docstring): the
    part beyond the limits, low-passed by ``kernel``, taken off (tapered), pass after pass; then
    the (tiny) rest clipped. Returns the projected record (``x`` itself when nothing binds) and,
    per channel that bound, its samples beyond the limit."""
    lim = np.asarray(limits, dtype=np.float64) * (1.0 - LIMIT_MARGIN)
    peaks = np.max(np.abs(x), axis=0)
    bound = np.flatnonzero(peaks > lim)
    if bound.size == 0:
        return x, {}
    out = np.array(x, dtype=np.float64, copy=True)
    counts = {}
    for c in bound:
        col = out[:, c]
        counts[int(c)] = int(np.count_nonzero(np.abs(col) > lim[c]))
        for _ in range(passes):
            excess = col - np.clip(col, -lim[c], lim[c])
            if not excess.any():
                break
            col -= np.convolve(excess, kernel, mode="same") * taper
        np.clip(col, -lim[c], lim[c], out=col)
    return out, counts


class LimitGuard:
    """Projects proposed drives onto the rig's drive limits and predicted response limits."""

    def __init__(self, drive_limits: Optional[np.ndarray], response_limits: Optional[np.ndarray]) -> None:
        self.drive_limits = _limits(drive_limits)
        self.response_limits = _limits(response_limits)
        self._frf: Optional[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = None  # freqs, G, Z, record freqs

    @property
    def needs_estimate(self) -> bool:
        """Response limits are known but the FRF to predict the response is not yet."""
        return self.response_limits is not None and self._frf is None

    def use_estimate(self, estimate: FrfEstimate, sample_rate: float, num_samples: int,
                     band: tuple[float, float], rcond: float = 1e-3) -> None:
        """G (eq 1) and Z (eq 2) on the FRF's lines up to the band's upper edge, for the prediction."""
        freqs = np.fft.rfftfreq(int(num_samples), 1.0 / float(sample_rate))
        stored = int(np.searchsorted(freqs, band[1], side="right"))
        inband = (estimate.freqs >= 0) & (estimate.freqs <= band[1])
        z = impedance(estimate.frf, estimate.freqs, band=band, drive_scale=estimate.drive_rms,
                      response_scale=estimate.response_rms, rcond=rcond)
        self._frf = (estimate.freqs[inband], np.ascontiguousarray(estimate.frf[inband]),
                     np.ascontiguousarray(z[inband]), freqs[:stored])

    def _lines_through(self, which: int, x: "np.ndarray | RecordDifference") -> np.ndarray:
        """G x (``which`` 1) or Z x (2) on the record's lines up to the band's edge: V(f) FFT(x)."""
        assert self._frf is not None
        f_frf, f_rec = self._frf[0], self._frf[3]
        return interpolated_matvec(f_frf, self._frf[which], f_rec, inband_spectrum(x, f_rec.size))

    def _through(self, which: int, x: "np.ndarray | RecordDifference") -> np.ndarray:
        """G x (``which`` 1) or Z x (2) on the record lines: IFFT(V(f) FFT(x))."""
        return record_from_lines(self._lines_through(which, x), x.shape[0])

    @staticmethod
    def _prediction_inside(kept: np.ndarray, lines: np.ndarray, num_samples: int,
                           response_now: Optional[np.ndarray]) -> bool:
        """Whether y_k + G delta (G delta given on its ``lines``), moved outwards by the margin
        (:func:`_worst`), is inside ``kept``: made a response channel at a time (no record-sized
        prediction when it is)."""
        for c in range(lines.shape[1]):
            predicted = record_from_lines(lines[:, c:c + 1], num_samples)
            now = None if response_now is None else response_now[:, c:c + 1]
            if not within(kept[c:c + 1], _worst(predicted, now)):
                return False
        return True

    @property
    def has_frf(self) -> bool:
        return self._frf is not None

    def free_share(self, limited: np.ndarray, response: np.ndarray) -> np.ndarray:
        """Per response channel, the free drives' share of a step's answer
        (:func:`~.limitedchannels.free_share` on this guard's G and Z)."""
        assert self._frf is not None
        f_frf, g, z, f_rec = self._frf
        return free_share(g, z, f_frf, f_rec, response, limited)

    def predicted_step(self, step: "np.ndarray | RecordDifference") -> np.ndarray:
        """G delta for a drive step delta (samples x drives)."""
        return self._through(1, step)

    def project(self, drive_now: np.ndarray, drive_next: np.ndarray, response_now: Optional[np.ndarray],
                taper: np.ndarray, kernel: np.ndarray) -> Projection:
        """``drive_next`` kept inside the limits (module docstring); ``response_now`` is y_k
        (None at rest), ``kernel`` the corrections' low-pass (:func:`band_kernel`)."""
        samples: dict[str, dict[int, int]] = {}
        u = self._project_drive(drive_next, taper, kernel, samples)
        scale = 1.0
        kind, channel, sample = ("drive", min(samples["drive"]), -1) if samples else ("", -1, -1)
        if self._checks_response(u):
            assert self.response_limits is not None
            kept = self.response_limits
            for attempt in range(RESPONSE_PASSES):
                lines = self._lines_through(1, RecordDifference(u, drive_now))        # G delta, once
                if self._prediction_inside(kept, lines, u.shape[0], response_now):    # a channel at a time
                    break
                y = _worst(record_from_lines(lines, u.shape[0]), response_now)
                del lines
                projected, counts = project_channels(y, kept, taper, kernel)
                if attempt == 0:
                    samples["response"] = counts
                    kind, channel = (kind, channel) if kind else ("response", min(counts))
                u = self._project_drive(u - self._through(2, y - projected) * taper[:, None], taper, kernel, samples)
            else:
                predicted = self.predicted_step(RecordDifference(u, drive_now))
                if not within(kept, _worst(predicted, response_now)):
                    scale, c, sample = largest_scale(response_now, (1.0 + RESPONSE_MARGIN) * predicted, kept)
                    kind, channel = "response", c
        return Projection(u, LimitScale(scale, kind, channel, sample, samples))

    def _project_drive(self, u: np.ndarray, taper: np.ndarray, kernel: np.ndarray,
                       samples: dict[str, dict[int, int]]) -> np.ndarray:
        if self.drive_limits is None or self.drive_limits.size != u.shape[1] or within(self.drive_limits, u):
            return u
        out, counts = project_channels(u, self.drive_limits, taper, kernel)
        seen = samples.setdefault("drive", {})
        for c, k in counts.items():
            seen[c] = max(seen.get(c, 0), k)
        return out

    def _checks_response(self, u: np.ndarray) -> bool:
        return (self.response_limits is not None and self._frf is not None
                and self.response_limits.size == self._frf[1].shape[1] and self._frf[1].shape[2] == u.shape[1])


def _worst(predicted: np.ndarray, response_now: Optional[np.ndarray]) -> np.ndarray:
    """The predicted response y_k + G delta moved outwards by :data:`RESPONSE_MARGIN` x |G delta|."""
    y = predicted if response_now is None else predicted + response_now
    return y + RESPONSE_MARGIN * np.sign(y) * np.abs(predicted)


def flank_samples(sample_rate: float, band_high: float) -> int:
    """How near a limited sample the error counts as the limits': :data:`NEAR_PERIODS` periods of
    the band's upper edge, in samples."""
    return max(1, int(np.ceil(NEAR_PERIODS * float(sample_rate) / float(band_high))))


def at_limit_windows(drive: np.ndarray, limits: Optional[np.ndarray], flank: int,
                     tolerance: float = 1e-3) -> np.ndarray:
    """Per sample, whether some drive channel sits at its limit within ``flank`` samples (a bool
    record): where the error left is the limits'."""
    n = drive.shape[0]
    mask = np.zeros(n, dtype=bool)
    lim = _limits(limits)
    if lim is None or lim.size != drive.shape[1]:
        return mask
    at = np.any(np.abs(drive) >= lim[None, :] * (1.0 - LIMIT_MARGIN - tolerance), axis=1)
    idx = np.flatnonzero(at)
    if idx.size:
        grow = np.zeros(n + 1, dtype=np.int64)
        np.add.at(grow, np.clip(idx - flank, 0, n), 1)
        np.add.at(grow, np.clip(idx + flank + 1, 0, n), -1)
        mask = np.cumsum(grow[:n]) > 0
    return mask


def _limits(values: Optional[np.ndarray]) -> Optional[np.ndarray]:
    if values is None:
        return None
    arr = np.asarray(values, dtype=np.float64).ravel()
    if arr.size == 0 or not np.all(np.isfinite(arr) & (arr > 0)):
        return None
    return arr
