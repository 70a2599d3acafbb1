"""The interface every emulated rig model implements: channels, limits, block-wise playouts.

A model (:class:`RigModel`) names its drive and response channels (:class:`ChannelSpec`, with
the interlock limit of each) and starts a :class:`Playout` of a drive; the playout is
simulated block by block (:meth:`Playout.advance`) from state carried between blocks, so a
playout simulated in blocks equals one simulated in one call, and can be ramped down to rest
mid-way (:meth:`Playout.ramp_down`).  A limit exceeded raises :class:`InterlockTrip`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np


class InterlockTrip(RuntimeError):
    """A playout stopped by a drive, response or stroke limit, as a real rig controller does.

    Parameters
    ----------
    channel : str
        The channel that tripped (a drive channel for drive limits and actuator strokes).
    reason : str
        One line.
    samples_played : int
        Drive samples played before the trip.
    partial_response : ndarray
        The response up to the trip, samples_played x response channels.
    """

    def __init__(self, channel: str, reason: str, samples_played: int, partial_response: np.ndarray) -> None:
        self.channel = channel
        self.reason = reason
        self.samples_played = int(samples_played)
        self.partial_response = partial_response
        super().__init__(f"interlock on {channel}: {reason} (after {samples_played} samples)")


@dataclass
class ChannelSpec:
    """One channel of a rig: name, engineering unit, interlock limit."""

    name: str
    unit: str
    limit: float  # |value| above this trips the interlock


#: (rows valid before the trip, channel, reason) as a playout's block hook reports a trip
BlockTrip = tuple[int, str, str]


def cosine_ramp(samples: int) -> np.ndarray:
    """A half-cosine from 1 down to 0 over ``samples`` samples (both ends included).

    Parameters
    ----------
    samples : int
        Length, at least 2.

    Returns
    -------
    ndarray
        ``0.5 (1 + cos(pi k / (samples - 1)))``, k = 0 .. samples - 1.
    """
    m = max(2, int(samples))
    return 0.5 * (1.0 + np.cos(math.pi * np.arange(m) / (m - 1)))


class RigModel:
    """Base class of the rig models.

    Subclasses set ``sample_rate`` (drive file rate, Hz), ``drives`` and ``responses`` (lists
    of :class:`ChannelSpec`) and implement :meth:`start_playout`.
    """

    name = "rig"
    sample_rate: float
    drives: list[ChannelSpec]
    responses: list[ChannelSpec]

    @property
    def drive_channels(self) -> list[str]:
        """Names of the drive channels, in order."""
        return [c.name for c in self.drives]

    @property
    def drive_units(self) -> list[str]:
        """Units of the drive channels."""
        return [c.unit for c in self.drives]

    @property
    def response_channels(self) -> list[str]:
        """Names of the response channels, in order."""
        return [c.name for c in self.responses]

    @property
    def response_units(self) -> list[str]:
        """Units of the response channels."""
        return [c.unit for c in self.responses]

    @property
    def drive_limits(self) -> np.ndarray:
        """Per drive channel, |u| above this trips the interlock."""
        return np.array([c.limit for c in self.drives])

    @property
    def response_limits(self) -> np.ndarray:
        """Per response channel, |y| above this trips the interlock."""
        return np.array([c.limit for c in self.responses])

    @property
    def backend(self) -> str:
        """What computes the responses (the suspension rig: its C kernel or the Python twin)."""
        return "python (numpy/scipy)"

    def check_drive(self, drive: np.ndarray) -> np.ndarray:
        """Validate a drive's shape, values and limits.

        Parameters
        ----------
        drive : ndarray
            samples x drive channels.

        Returns
        -------
        ndarray
            The drive as float64 (a copy).  ValueError (one line) on a wrong shape or NaN/Inf;
            InterlockTrip (0 samples played) when a value exceeds its drive limit.
        """
        drive = np.array(drive, dtype=np.float64)
        if drive.ndim != 2 or drive.shape[1] != len(self.drives):
            raise ValueError(f"drive has shape {drive.shape}, the rig needs samples x {len(self.drives)} channels")
        if not np.all(np.isfinite(drive)):
            raise ValueError("drive contains NaN or Inf")
        over = np.abs(drive) > self.drive_limits
        if over.any():
            i, c = np.argwhere(over)[0]
            raise InterlockTrip(self.drives[c].name,
                                f"drive limit {self.drives[c].limit:g} {self.drives[c].unit} exceeded "
                                f"({drive[i, c]:.6g} at sample {i})", 0,
                                np.zeros((0, len(self.responses))))
        return drive

    def start_playout(self, drive: np.ndarray, *, response_limits: bool = True) -> "Playout":
        """Start a playout of ``drive`` (checked by :meth:`check_drive`), simulated on demand.

        Parameters
        ----------
        drive : ndarray
            samples x drive channels.
        response_limits : bool
            False: do not trip on response limits (the drive limits and strokes still trip).

        Returns
        -------
        Playout
            The model's playout, at sample 0.
        """
        raise NotImplementedError  # pragma: no cover - abstract

    def play(self, drive: np.ndarray) -> np.ndarray:
        """Play a whole drive in one call.

        Parameters
        ----------
        drive : ndarray
            samples x drive channels.

        Returns
        -------
        ndarray
            The response, samples x response channels; InterlockTrip when a limit is exceeded.
        """
        return self.start_playout(drive).run()


class Playout:
    """One playout of a drive on a model, simulated block by block from carried state.

    Subclasses implement :meth:`_simulate_block`; the base keeps the drive (which
    :meth:`ramp_down` may shorten), the response so far and the response-limit check.
    """

    def __init__(self, model: RigModel, drive: np.ndarray, *, response_limits: bool = True) -> None:
        self.model = model
        self.drive = model.check_drive(drive)
        self.played = 0
        self.ramp_start: Optional[int] = None
        self._check_limits = bool(response_limits)
        self._out: Optional[np.ndarray] = None     # the response, filled block by block (no concatenation)

    @property
    def length(self) -> int:
        """Samples the playout will play (the drive's length; shorter after :meth:`ramp_down`)."""
        return int(self.drive.shape[0])

    @property
    def done(self) -> bool:
        """Whether every sample has been played."""
        return self.played >= self.length

    def response(self) -> np.ndarray:
        """The response so far.

        Returns
        -------
        ndarray
            played x response channels.
        """
        if self._out is None:
            return np.zeros((0, len(self.model.responses)))
        return self._out[:self.played]

    def advance(self, samples: Optional[int] = None) -> np.ndarray:
        """Simulate the next block.

        Parameters
        ----------
        samples : int, optional
            Block length; None = the rest of the drive.

        Returns
        -------
        ndarray
            The block's response, rows x response channels (empty when done).  InterlockTrip
            (with the whole response up to the trip) when a response limit or stroke is exceeded.
        """
        start = self.played
        stop = self.length if samples is None else min(self.length, start + max(1, int(samples)))
        if stop <= start:
            return np.zeros((0, len(self.model.responses)))
        rows, trip = self._simulate_block(start, stop)
        if self._check_limits:
            trip = self._response_limit_trip(rows, start, trip)
        if trip is not None:
            rows = rows[:trip[0]]
        self._keep(rows)
        self.played += rows.shape[0]
        if trip is not None:
            raise InterlockTrip(trip[1], trip[2], self.played, self.response())
        return rows

    def _keep(self, rows: np.ndarray) -> None:
        """Append a block to the response buffer (sized for the whole drive once; a ramp-down
        that lengthens the playout grows it)."""
        need = self.played + rows.shape[0]
        if self._out is None or self._out.shape[0] < need:
            grown = np.empty((max(need, self.length), rows.shape[1]), dtype=np.result_type(rows.dtype, np.float64))
            if self._out is not None:
                grown[:self.played] = self._out[:self.played]
            self._out = grown
        self._out[self.played:need] = rows

    def run(self) -> np.ndarray:
        """Play the rest of the drive in one block.

        Returns
        -------
        ndarray
            The whole response, length x response channels.
        """
        self.advance(None)
        return self.response()

    def ramp_down(self, samples: int) -> int:
        """Replace the rest of the drive by a ramp to zero from the next sample (an abort).

        The next drive sample u[a] (towards which the last block already interpolated) is
        multiplied by :func:`cosine_ramp`; the playout ends at rest, ``samples`` later.

        Parameters
        ----------
        samples : int
            Length of the ramp (at least 2).

        Returns
        -------
        int
            The ramp's length, or 0 when nothing was played yet (the rig is at rest: the
            playout ends now) or everything was.
        """
        a = self.played
        if a >= self.length:
            return 0
        if a == 0:
            self.drive = self.drive[:0]
            self.ramp_start = 0
            return 0
        ramp = cosine_ramp(samples)
        self.drive = np.concatenate([self.drive[:a], self.drive[a] * ramp[:, None]], axis=0)
        self.ramp_start = a
        return int(ramp.size)

    def _response_limit_trip(self, rows: np.ndarray, start: int, trip: Optional[BlockTrip]) -> Optional[BlockTrip]:
        """The earlier of the block's own trip and the first response over its limit."""
        valid = rows if trip is None else rows[:trip[0]]
        over = np.abs(valid) > self.model.response_limits
        if not over.any():
            return trip
        i, c = (int(v) for v in np.argwhere(over)[0])
        spec = self.model.responses[c]
        return (i, spec.name, f"response limit {spec.limit:g} {spec.unit} exceeded "
                              f"({valid[i, c]:.6g} at sample {start + i})")

    def _simulate_block(self, start: int, stop: int) -> tuple[np.ndarray, Optional[BlockTrip]]:
        """Simulate drive samples [start, stop): the response rows and a trip, if any.

        Rows up to the trip (all of them when there is none) are valid; the state is carried
        to the next call.
        """
        raise NotImplementedError  # pragma: no cover - abstract
