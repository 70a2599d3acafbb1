"""Every drive the campaign plays or writes starts and ends at exactly zero.

The played record is the target section with a lead-in and a lead-out over which the drive is
tapered to zero (:mod:`.context`). A step made in the frequency domain after the taper — band
gains, complex gains, window gains applied to the tapered direction Z e — is a circular
filtering of the record: it smears a little of the section into the lead-in and lead-out, and
the drive then starts and ends a few newtons or a tenth of a millimetre off zero, a step for
the controller that starts it. :func:`zero_ends` is the one place where this is undone, at the
boundary between the update strategies and the rig: the runner applies it to every drive
before it is played (and so before any drive is written: the written drives are the played
ones) and the run's writers apply it again to whatever they write.

The correction fades each end value out along the taper w (0 at the record's first and last
sample, 1 over the section): over the lead-in u - u[0] (1 - w), over the lead-out
u - u[-1] (1 - w). It is exact (the end samples become 0.0), smooth (no new step anywhere),
bounded by the end values themselves, leaves the target section untouched and is idempotent: a
drive whose ends are already zero — the classical update's, u0 = level Z r, every preset whose
gain is one number — is returned unchanged, bit for bit.
"""
from __future__ import annotations

import numpy as np


def zero_ends(drive: np.ndarray, taper: np.ndarray) -> np.ndarray:
    """``drive`` (samples x channels) with its first and last samples faded to exactly zero.

    Parameters
    ----------
    drive : ndarray
        A drive as played (lead-in, target section, lead-out), samples x channels.
    taper : ndarray
        The campaign's taper per sample (:attr:`~.context.CampaignContext.taper`): 0 at the
        first and last sample, 1 over the target section.

    Returns
    -------
    ndarray
        ``drive`` itself when both ends are already zero on every channel; otherwise a new array
        with ``u[0] (1 - w)`` taken off the lead-in and ``u[-1] (1 - w)`` off the lead-out (the
        half of the record each end belongs to), and the end samples set to 0.0.
    """
    u = np.asarray(drive)
    if u.ndim != 2 or u.shape[0] < 2 or u.shape[0] != taper.shape[0]:
        return u
    first, last = u[0], u[-1]
    if not (np.any(first) or np.any(last)):
        return u
    n = u.shape[0]
    half = n // 2
    out = np.array(u, dtype=np.float64, copy=True)
    fade_in = 1.0 - np.asarray(taper[:half], dtype=np.float64)
    fade_out = 1.0 - np.asarray(taper[half:], dtype=np.float64)
    lead_in = np.flatnonzero(fade_in)
    lead_out = np.flatnonzero(fade_out)
    if lead_in.size:
        rows = slice(0, int(lead_in[-1]) + 1)
        out[rows] -= fade_in[rows, None] * first[None, :]
    if lead_out.size:
        rows = slice(half + int(lead_out[0]), n)
        out[rows] -= fade_out[int(lead_out[0]):, None] * last[None, :]
    out[0] = 0.0
    out[-1] = 0.0
    return out


def ends_are_zero(drive: np.ndarray) -> bool:
    """Whether the first and last samples of every channel are exactly zero."""
    u = np.asarray(drive)
    return bool(u.shape[0] > 0 and not np.any(u[0]) and not np.any(u[-1]))
