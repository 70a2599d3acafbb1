"""Identification: the white-pink noise drive, the H1 FRF estimate and the record impedance.

Public so that scripts, tests and a lab reuse the same steps as the campaign runner:
``identify(rig, config)`` plays the noise on a rig and returns the :class:`FrfEstimate`;
:func:`identification_noise` and :func:`estimate_from_playout` are the two halves.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

from ..frf import FrfEstimate, h1_frf
from ..impedance import Impedance, record_impedance
from ..signals import white_pink_noise
from .config import CampaignConfig, CampaignError

#: precision of the campaign's impedance lines (see :func:`campaign_impedance`): complex64
IMPEDANCE_DTYPE: type = np.complex64


def drive_channel_count(rig: Any, default: int) -> int:
    """The rig's number of drive channels (``drive_channels`` or ``drive_limits``), else ``default``."""
    for attr in ("drive_channels", "drive_limits"):
        v = getattr(rig, attr, None)
        if v is not None:
            return len(v)
    return default


def identification_rms(config: CampaignConfig, rig: Any, num_drives: int) -> np.ndarray:
    """Noise RMS per drive channel: ``config.identification_rms``, or the level times the rig's limits."""
    if config.identification_rms is not None:
        rms = np.asarray(config.identification_rms, dtype=np.float64).ravel()
        if rms.size not in (1, num_drives):
            raise CampaignError(f"identification_rms: {rms.size} values for {num_drives} drive channels")
        return np.broadcast_to(rms, (num_drives,)).copy()
    limits = getattr(rig, "drive_limits", None)
    if limits is None or len(limits) == 0:
        raise CampaignError("identification_rms: the rig states no drive_limits, so give the "
                            "identification noise RMS per drive channel")
    limits = np.asarray(limits, dtype=np.float64)
    if limits.size != num_drives or not np.all(np.isfinite(limits) & (limits > 0)):
        raise CampaignError(f"rig drive_limits: expected {num_drives} positive values, got {limits.tolist()}")
    return config.identification_level * limits


def identification_noise(config: CampaignConfig, sample_rate: float, rms: np.ndarray,
                         rng: np.random.Generator) -> np.ndarray:
    """White-pink noise (section V, [3]) for ``config``: samples x drive channels.

    White from the band's lower edge to the corner, pink (1/f) up to the band's upper edge
    (at most 0.45 x the sample rate), each channel scaled to its ``rms``; length and corner
    from :meth:`~.config.CampaignConfig.scales`.
    """
    sc = config.scales(sample_rate)
    n = int(round(sc.identification_s * sample_rate))
    if n < 4 * sc.nfft:
        raise CampaignError(f"identification_s: {sc.identification_s:g} s gives fewer than 4 segments "
                            f"of nfft={sc.nfft}")
    if config.band[0] >= 0.45 * sample_rate:
        raise CampaignError(f"band_low_hz: {config.band[0]:g} Hz is above 0.45 x the rig's sample rate "
                            f"{sample_rate:g} Hz")
    f_max = min(config.band[1], 0.45 * sample_rate)
    return white_pink_noise(n, len(rms), sample_rate, f_min=config.band[0], f_corner=min(sc.f_corner, f_max),
                            f_max=f_max, rms=rms, rng=rng)


def check_noise_within_limits(noise: np.ndarray, limits: Optional[np.ndarray]) -> None:
    """CampaignError naming ``identification_level`` if the noise would cross a drive limit."""
    if limits is None or len(limits) == 0:
        return
    limits = np.asarray(limits, dtype=np.float64)
    peak = np.max(np.abs(noise), axis=0)
    over = np.flatnonzero(peak > limits)
    if over.size:
        c = int(over[0])
        raise CampaignError(f"identification_level: the noise peaks at {peak[c]:.6g} on drive channel {c + 1}, "
                            f"beyond its limit {limits[c]:.6g}; lower identification_level")


def estimate_from_playout(noise: np.ndarray, response: np.ndarray, sample_rate: float,
                          config: CampaignConfig) -> FrfEstimate:
    """The H1 FRF estimate (eq 1's G, section V) of an identification playout."""
    return h1_frf(noise, response, sample_rate, nfft=config.scales(sample_rate).nfft)


def identify(rig: Any, config: Optional[CampaignConfig] = None, *,
             rng: Optional[np.random.Generator] = None) -> FrfEstimate:
    """Identify ``rig``: play the white-pink noise of ``config`` and estimate its FRF (H1).

    ``rig`` has ``sample_rate``, ``play(drive) -> response`` and ``drive_limits`` (or give
    ``config.identification_rms``). ``rng`` defaults to ``default_rng(config.seed)``, as the
    campaign runner uses, so the same seed gives the same noise.
    """
    cfg = config or CampaignConfig()
    fs = float(rig.sample_rate)
    n_drive = drive_channel_count(rig, default=0)
    if n_drive == 0 and cfg.identification_rms is not None:
        n_drive = int(np.asarray(cfg.identification_rms).size)
    rms = identification_rms(cfg, rig, n_drive)
    noise = identification_noise(cfg, fs, rms, rng if rng is not None else np.random.default_rng(cfg.seed))
    check_noise_within_limits(noise, getattr(rig, "drive_limits", None))
    response = np.asarray(rig.play(noise), dtype=np.float64)
    return estimate_from_playout(noise, response, fs, cfg)


def campaign_impedance(estimate: FrfEstimate, config: CampaignConfig, sample_rate: float,
                       num_samples: int) -> Impedance:
    """The impedance of ``estimate`` on the campaign's records (eq 2), as the runner builds it.

    Stored as :data:`IMPEDANCE_DTYPE`, complex64: half the memory of complex128 (0.39 instead of
    0.78 GiB for 24 channels x 30 min at 512 Hz), and a relative precision of 6e-8 where the
    identified model is right to about 1e-2. Measured (scripts/benchmark_convergence, default
    rig and ``--zoo``): every method on every rig takes the same iterations and playouts as with
    complex128 (152 of 152), final errors equal to 0.001 % except the paper preset's (0.11 %).
    The SVD, the spectra and the records stay float64/complex128.
    """
    return record_impedance(estimate, band=config.band, sample_rate=sample_rate, num_samples=num_samples,
                            rcond=config.rcond, dtype=IMPEDANCE_DTYPE)
