"""The campaign's own scales: every length and frequency the method uses, from the band and the sample rate.

Nothing in the method is written in hertz or seconds of one rig: a lab runs at 256, 409.6, 512,
1024 or 2048 Hz with control bands from a few to a few hundred hertz, so each length or
frequency left at 0 (or None) in :class:`~.config.CampaignConfig` follows from the band
(f_lo, f_hi) and the rig's sample rate fs:

* the identification's line spacing df = min(f_lo, f_hi / 200) (f_hi / 200 when f_lo = 0): the
  band's lowest frequency is resolved, and the band has at least 200 lines; ``nfft`` is the
  power of two with fs / nfft <= df;
* the identification noise lasts 16 segments of nfft (31 H1 averages with half overlap);
* the white/pink corner of that noise is f_hi / 10;
* the lead-in and lead-out of every drive last a quarter period of the band's lowest resolved
  frequency, 1 / (4 max(f_lo, fs / nfft)): the drive is ramped from and to rest slowly against
  everything the band holds.

At the default band (0.25-50 Hz) and 256 Hz these are the values the method was measured with:
nfft 1024, 64 s, 5 Hz, 1 s. The error shapers' windows are lengths in periods of f_hi (their
options), the gain bands log-spaced between the band's edges (:mod:`.gainrules`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: lines the identification resolves across the band at least
BAND_LINES = 200
#: H1 segments of the identification noise (31 averages with half overlap)
SEGMENTS = 16


@dataclass(frozen=True)
class CampaignScales:
    """The resolved lengths and frequencies of a campaign (see the module docstring)."""

    sample_rate: float
    band: tuple[float, float]
    nfft: int
    identification_s: float
    f_corner: float
    lead_s: float

    @property
    def line_spacing(self) -> float:
        """The identification's FRF line spacing, Hz."""
        return self.sample_rate / self.nfft


def auto_nfft(band: tuple[float, float], sample_rate: float) -> int:
    """The power of two whose line spacing fs / nfft is at most min(f_lo, f_hi / 200) (at least 16)."""
    lo, hi = float(band[0]), float(band[1])
    spacing = min(lo, hi / BAND_LINES) if lo > 0 else hi / BAND_LINES
    return max(16, 1 << math.ceil(math.log2(float(sample_rate) / spacing - 1e-9)))


def campaign_scales(config: Any, sample_rate: float) -> CampaignScales:
    """The scales of ``config`` (a CampaignConfig) on a rig at ``sample_rate``: its own values
    where it gives them, derived ones where it leaves 0 (``nfft``, ``identification_s``,
    ``f_corner``) or None (``lead_s``)."""
    fs = float(sample_rate)
    band = (float(config.band[0]), float(config.band[1]))
    nfft = int(config.nfft) if config.nfft else auto_nfft(band, fs)
    identification_s = float(config.identification_s) if config.identification_s else SEGMENTS * nfft / fs
    f_corner = float(config.f_corner) if config.f_corner else band[1] / 10.0
    lead_s = float(config.lead_s) if config.lead_s is not None else 1.0 / (4.0 * max(band[0], fs / nfft))
    return CampaignScales(fs, band, nfft, identification_s, f_corner, lead_s)
