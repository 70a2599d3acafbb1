"""The fixed frame of one campaign: the extended target, its section, the drive taper, the weights.

Every played record is the target section with ``lead_s`` of zero target before and after
(lead-in and lead-out); the drive is tapered to zero there, so the periodic-record
assumption of the per-line update holds. Channels weigh by their target RMS in every
inner product (eq 39 is relative per channel).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Protocol

import numpy as np

from ..signals import cosine_taper, relative_rms_error_pct, sum_squared_difference
from ..ilc import TrackingError
from ..spectra import inband_spectrum
from .checks import CampaignError


class FrameSettings(Protocol):
    """What the frame takes from the campaign's configuration (a ``CampaignConfig``)."""

    initial_level: float
    band: tuple[float, float]

    def scales(self, sample_rate: float) -> Any: ...


@dataclass(frozen=True)
class CampaignContext:
    """What every strategy step needs and nothing changes during a campaign.

    Only the target section is kept: the played-length target (:attr:`target_ext`) is made
    when asked for, and the error and its norm are formed from the section directly, so a
    campaign holds one copy of a 177 MB target (24 x 30 min at 512 Hz), not two.
    """

    initial_level: float      # the initial drive's level (u0 = level Z r)
    band: tuple[float, float]  # the control band (f_lo, f_hi), Hz
    sample_rate: float
    target: np.ndarray        # the target section, samples x response channels
    lead: int                 # lead-in (= lead-out) samples
    taper: np.ndarray         # per sample: 0 -> 1 over the lead-in, 1, 1 -> 0 over the lead-out
    weights: np.ndarray       # 1 / target RMS per channel
    _held: dict = field(default_factory=dict, compare=False, repr=False)   # the target's spectrum while held

    @property
    def section(self) -> slice:
        return slice(self.lead, self.lead + self.target.shape[0])

    @property
    def num_samples(self) -> int:
        """Samples of every played record (target plus lead-in and lead-out)."""
        return int(self.target.shape[0] + 2 * self.lead)

    @property
    def target_ext(self) -> np.ndarray:
        """The target with lead-in and lead-out of zeros (the played length); a new array on every call."""
        out = np.zeros((self.num_samples, self.target.shape[1]))
        out[self.section] = self.target
        return out

    def hold_target_spectrum(self, lines: int) -> None:
        """Keep the played-length target's spectrum on its first ``lines`` lines while the initial
        drive and the first QNILC step are made (u0 = level Z r, the first gains and the first step
        use it); :meth:`target_lines` answers from it until :meth:`release_target_spectrum`."""
        self._held.pop("spectrum", None)
        self._held["spectrum"] = inband_spectrum(self.target_ext, lines)

    def target_lines(self, lines: int) -> np.ndarray:
        """The played-length target's spectrum on its first ``lines`` lines (lines x channels),
        a channel at a time: no record-sized copy (the held spectrum when it covers them)."""
        held: Optional[np.ndarray] = self._held.get("spectrum")
        if held is not None and held.shape[0] >= lines:
            return held[:lines].copy()
        out = np.empty((lines, self.target.shape[1]), dtype=np.complex128)
        column = np.zeros(self.num_samples)
        for c in range(self.target.shape[1]):
            column[self.section] = self.target[:, c]
            out[:, c] = np.fft.rfft(column)[:lines]
        return out

    def release_target_spectrum(self) -> None:
        self._held.pop("spectrum", None)

    def error(self, response: np.ndarray) -> np.ndarray:
        """e = r - y on the whole played record."""
        e = np.negative(response)
        e[self.section] += self.target
        return e

    def tracking_error(self, response: np.ndarray) -> TrackingError:
        """e = r - y as :class:`~ilc_drivefile.core.ilc.TrackingError`: made a channel at a time
        where the gains take its spectrum (no record-sized copy)."""
        return TrackingError(self.target, self.section, response)

    def total_error(self, response: np.ndarray) -> float:
        """||e||^2 weighted by the target RMS per channel (eq 10's norm, relative channels).

        Summed in chunks: no copy of e = r - y.
        """
        sec = self.section
        sq = sum_squared_difference(self.target, response[sec])
        sq += np.einsum("ij,ij->j", response[:sec.start], response[:sec.start])
        sq += np.einsum("ij,ij->j", response[sec.stop:], response[sec.stop:])
        return float(sq @ (self.weights ** 2))

    def rms_error_pct(self, response: np.ndarray) -> np.ndarray:
        """Eq 39 per channel on the target section."""
        return relative_rms_error_pct(self.target, response[self.section])


def make_context(target: np.ndarray, config: FrameSettings, sample_rate: float) -> CampaignContext:
    """Check the target (samples x channels, finite, no all-zero channel) and build the frame."""
    fs = float(sample_rate)
    if not (np.isfinite(fs) and fs > 0):
        raise CampaignError(f"rig sample_rate: invalid value {sample_rate!r}")
    target = np.asarray(target, dtype=np.float64)
    if target.ndim != 2 or target.shape[0] < 16:
        raise CampaignError(f"target: expected samples x channels (at least 16 samples), got shape {target.shape}")
    if not np.all(np.isfinite(target)):
        raise CampaignError("target: contains NaN or Inf")
    rms = np.sqrt(np.einsum("ij,ij->j", target, target) / target.shape[0])
    if np.any(rms <= 0):
        c = int(np.flatnonzero(rms <= 0)[0])
        raise CampaignError(f"target: channel {c + 1} is all zero (its relative error is undefined)")
    lead = int(round(config.scales(fs).lead_s * fs))
    n = target.shape[0] + 2 * lead
    taper = np.ones(n)
    if lead > 0:
        edge = cosine_taper(2 * lead, lead)[:lead]
        taper[:lead] = edge
        taper[n - lead:] = edge[::-1]
    return CampaignContext(initial_level=float(config.initial_level),
                           band=(float(config.band[0]), float(config.band[1])), sample_rate=fs, target=target, lead=lead, taper=taper, weights=1.0 / rms)
