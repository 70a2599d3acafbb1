"""Where drive limits bind: the drives at their limits, the responses only they correct, and steps whose free drives leave those responses alone.

A step d = Z e asks every drive for its share of correcting every response. Where a drive sits
at its limit, the projection (:mod:`.limits`) takes its share off, but the free drives still
play theirs of the responses that drive was to correct: Z's cross terms compensate an action
that never happens, and the campaign's fixed point (Z e = 0 wherever no limit binds) leaves a
share of the limited responses' error in the free ones. Measured on the operating envelope: 24
channels of a bump-stop rig with 14 drives at their limits, the free channels ended at 5-9 %
where the unconstrained converged drive clipped by hand has 0.5 %.

So once a drive limit binds, for the next steps:

* the **limited drives** are the drive channels that reach their limit in the accepted drive;
* a **limited response** is one whose step answer goes mostly through them: with Z = G^-1 a
  step's answer in response c is sum_j G_cj Z_jc = 1, and the free drives' share of it,
  phi_c = Re sum_{j free} G_cj Z_jc weighted over the FRF's lines by the response's power, is
  below :data:`FREE_SHARE` (:func:`free_share`);
* the step's free drives are Z applied to the error without the limited responses' columns; the
  limited drives keep the whole Z e, so a limited response is still corrected by its drives on
  the samples next to the limits (:func:`blocked_direction`).

Then the free responses converge as if no limit bound (their drives take every error but the
limits' own), and the fixed point in a limited response is the one its drives reach alone. On a
rig where no limit binds nothing changes. Records are samples x channels.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..spectra import inband_spectrum
from .state import CampaignState

#: the memory slot (every method keeps it; written by the runner after each accepted iteration)
SLOT = "limited-channels"
#: a response is a limited one when less than this share of a step's answer in it goes through
#: the free drives (a majority: the free drives cannot correct it alone)
FREE_SHARE = 0.5
#: a drive channel is at its limit when its peak is within this share of it (as the report's)
AT_LIMIT = 1e-3


@dataclass
class LimitedChannelsMemory:
    """1.0 per drive channel at its limit (``drives``) and per limited response (``responses``);
    None while no limit binds (or every drive or no response is limited)."""

    drives: Optional[np.ndarray] = None
    responses: Optional[np.ndarray] = None

    @property
    def active(self) -> bool:
        return self.drives is not None and self.responses is not None


def limited_channels_memory(state: CampaignState) -> LimitedChannelsMemory:
    return state.memory.slot(SLOT, LimitedChannelsMemory)


def drives_at_limits(drive: np.ndarray, limits: np.ndarray, tolerance: float = AT_LIMIT) -> np.ndarray:
    """Per drive channel, whether ``drive`` (samples x channels) reaches its limit anywhere."""
    lim = np.asarray(limits, dtype=np.float64)
    return np.max(np.abs(drive), axis=0) >= lim * (1.0 - tolerance)


def mark_limited_channels(memory: LimitedChannelsMemory, drive: Optional[np.ndarray], response: Optional[np.ndarray],
                          limits: Optional[np.ndarray],
                          share: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
    """Set ``memory`` from the accepted ``drive`` and ``response``: the drives at their ``limits``
    and the responses whose free share (``share(limited drives, response)``, :func:`free_share`)
    is below :data:`FREE_SHARE` (``share`` is called only when some but not every drive is at its
    limit); cleared while no limit binds, every drive is limited or no response is."""
    memory.drives = memory.responses = None
    if limits is None or drive is None or response is None or limits.size != drive.shape[1]:
        return
    at = drives_at_limits(drive, limits)
    if not at.any() or at.all():
        return
    responses = share(at, response) < FREE_SHARE
    if responses.any():
        memory.drives, memory.responses = at.astype(np.float64), responses.astype(np.float64)


def free_share(frf: np.ndarray, impedance: np.ndarray, frf_freqs: np.ndarray, record_freqs: np.ndarray,
               response: np.ndarray, limited: np.ndarray) -> np.ndarray:
    """Per response channel c, the free drives' share of a step's answer: phi_c (module docstring).

    Parameters
    ----------
    frf, impedance : ndarray
        G (F, M, N) and Z (F, N, M) on the FRF's lines ``frf_freqs``.
    record_freqs : ndarray
        The record's lines up to the band's edge.
    response : ndarray
        The response (samples x M) whose power per line weighs the FRF's lines (binned to the nearest).
    limited : ndarray of bool
        The limited drives (N).

    Returns
    -------
    ndarray
        M shares; 1 where the response has no power in the band.
    """
    power = np.abs(inband_spectrum(response, record_freqs.size)) ** 2
    nearest = np.clip(np.searchsorted(frf_freqs, record_freqs), 0, frf_freqs.size - 1)
    weight = np.zeros((frf_freqs.size, response.shape[1]))
    np.add.at(weight, nearest, power)
    free = ~np.asarray(limited, dtype=bool)
    through_free = np.einsum("fcj,fjc->fc", frf[:, :, free], impedance[:, free, :]).real
    through_all = np.einsum("fcj,fjc->fc", frf, impedance).real
    num = np.sum(through_free * weight, axis=0)
    den = np.sum(through_all * weight, axis=0)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)


def blocked_direction(apply: Callable[[np.ndarray], np.ndarray], error: np.ndarray,
                      memory: Optional[LimitedChannelsMemory]) -> np.ndarray:
    """d = Z e (``apply``) with the free drives' columns made without the limited responses' error.

    Z is linear, so the free drives' part is d - Z e_l, e_l the error on the limited responses
    only: one more application of Z, only while a limit binds.
    """
    d = apply(error)
    if memory is None or not memory.active:
        return d
    assert memory.drives is not None and memory.responses is not None
    limited = memory.responses > 0.5
    free = memory.drives < 0.5
    if not limited.any() or not free.any() or limited.size != error.shape[1] or free.size != d.shape[1]:
        return d
    part = np.zeros_like(error)
    part[:, limited] = error[:, limited]
    d[:, free] -= apply(part)[:, free]
    return d
