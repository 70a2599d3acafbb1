"""What the playout controller takes and gives: drive requests, outcomes, states, blocks.

:func:`validate_drive` checks a request against a rig (channels by name, units, sample rate,
equal non-zero lengths, finite) and puts its channels in the rig's order.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from .core.base import RigModel

__all__ = ["DriveRequest", "Outcome", "RigState", "BlockEvent", "validate_drive"]


@dataclass(frozen=True)
class DriveRequest:
    """A drive to play, as it arrived (one array per channel; nothing checked yet)."""

    drive_id: str
    rig_name: str                      #: the rig the drive is addressed to
    sample_rate: float
    channels: Sequence[str]
    units: Sequence[str]
    samples: Sequence[np.ndarray]      #: one 1-D array per channel
    purpose: int = 0                   #: passed through to the answer
    iteration: int = -1                #: passed through to the answer
    deadline_s: float = 0.0            #: not started nor played on this long after ``received`` (0: none)
    lease_s: float = 0.0               #: ramped down when its requester's lease lapses this long (0: no lease)
    received: float = 0.0              #: time.monotonic() when it arrived (0: when it is handled)

    @classmethod
    def from_array(cls, drive_id: str, data: np.ndarray, *, rig_name: str, sample_rate: float,
                   channels: Sequence[str], units: Sequence[str] = (), purpose: int = 0,
                   iteration: int = -1) -> "DriveRequest":
        """A request from a samples x channels array.

        Parameters
        ----------
        drive_id : str
            The drive's id.
        data : ndarray
            samples x channels.
        rig_name : str
            The rig it is addressed to.
        sample_rate : float
            Hz.
        channels, units : sequence of str
            Per column (units may be empty: not checked).
        purpose, iteration : int
            Passed through to the answer.

        Returns
        -------
        DriveRequest
            The request.
        """
        data = np.asarray(data, dtype=np.float64)
        units = list(units) or [""] * data.shape[1]
        return cls(drive_id, rig_name, float(sample_rate), list(channels), units,
                   [data[:, i] for i in range(data.shape[1])], purpose, iteration)


@dataclass(frozen=True)
class Outcome:
    """The answer to a drive: a result name, the reason, and what was played."""

    request: DriveRequest
    result: str                        #: completed, tripped, rejected or aborted
    reason: str = ""                   #: one line, empty when completed
    channel: str = ""                  #: the channel an interlock tripped on
    samples_played: int = 0            #: drive samples played (before an abort's ramp)
    response: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  #: samples_played x responses
    drive_played: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  #: as played, ramp included
    from_cache: bool = False           #: a retried id answered from the cache

    @property
    def drive_id(self) -> str:
        """The id of the drive this answers."""
        return self.request.drive_id


@dataclass(frozen=True)
class RigState:
    """A snapshot of the rig controller's state (what RigStatus carries)."""

    state: str
    reason: str
    channel: str
    drive_id: str
    progress: float
    playouts_completed: int


@dataclass(frozen=True)
class BlockEvent:
    """A block of response computed (and, in real time, due): for streaming."""

    drive_id: str
    first_sample: int
    total_samples: int
    response: np.ndarray               #: rows x response channels


def validate_drive(req: DriveRequest, model: RigModel) -> tuple[Optional[np.ndarray], str]:
    """Check a drive against the rig and put its channels in the rig's order.

    Parameters
    ----------
    req : DriveRequest
        The drive.
    model : RigModel
        The rig.

    Returns
    -------
    drive : ndarray or None
        samples x drive channels in the rig's order, or None when the drive is invalid.
    reason : str
        Why it is invalid (one line), else "".
    """
    names, want = [str(c) for c in req.channels], model.drive_channels
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        return None, f"drive channel names repeat: {', '.join(dup)}"
    if set(names) != set(want):
        missing, unknown = [n for n in want if n not in names], [n for n in names if n not in want]
        parts = ([f"missing {', '.join(missing)}"] if missing else []) + \
                ([f"unknown {', '.join(unknown)}"] if unknown else [])
        return None, f"drive channels {names} do not match the rig's {want}: {'; '.join(parts)}"
    order = [names.index(n) for n in want]
    units = list(req.units) + [""] * (len(names) - len(req.units))
    for i, spec in zip(order, model.drives):
        if units[i] and units[i] != spec.unit:
            return None, f"drive channel {spec.name} is in {units[i]}, the rig takes {spec.unit}"
    fs = float(model.sample_rate)
    if not abs(float(req.sample_rate) - fs) <= 1e-9 * fs:
        return None, f"drive sample_rate {req.sample_rate:g} Hz, the rig plays {fs:g} Hz"
    lengths = sorted({int(np.size(req.samples[i])) for i in order})
    if len(lengths) != 1 or lengths[0] == 0:
        return None, f"drive channels have unequal or zero lengths {lengths}"
    data = np.stack([np.asarray(req.samples[i], dtype=np.float64).ravel() for i in order], axis=1)
    bad = ~np.isfinite(data)
    if bad.any():
        k, c = (int(v) for v in np.argwhere(bad)[0])
        return None, f"drive contains NaN or Inf ({want[c]}, sample {k})"
    return data, ""
