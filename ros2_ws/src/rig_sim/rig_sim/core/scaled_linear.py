"""The N-channel linear rig for scale runs: a well-conditioned plant with weak cross-coupling, cheap to simulate.

``make_rig("linear", channels=N)`` builds it for N != 3 (N = 3 is the benign 3x3 plant of
:func:`rig_sim.core.published.benign_linear_rig`, unchanged).  Response m is

    y_m = D_m(u_m) + sum_a C[m, a] H(u_a) + noise,

with D_m a closed-loop force loop (unity static gain, second order, natural frequency 18-30 Hz
and damping 0.5-0.65 varying over the channels), H one second-order coupling path (12 Hz,
damping 0.4, unity static gain) shared by every pair, and C a fixed coupling matrix with zero
diagonal whose entries are 0.5-4 % (row sums below 0.3): every channel's own loop dominates
(in 0-50 Hz the off-diagonal row sums stay below 0.41 of the diagonal, measured, and the FRF
matrix's condition number below 3.2 up to 0.49 fs for any N; tested).  The channels are not physical: a plant for sizing, timing and scale tests.

Cheap: D is N ``lfilter`` calls over the whole block, H one ``lfilter`` over all N columns at
once and C one matrix product; 24 channels x 30 min at 512 Hz play in a few seconds in-process.
Filter states are carried, so block-wise playouts equal one call.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from scipy.signal import lfilter

from .base import BlockTrip, ChannelSpec, Playout, RigModel
from .published import second_order

__all__ = ["MultiChannelLinearRig", "MultiChannelPlayout", "MAX_CHANNELS"]

#: the most channels the node accepts (24 is the scale target; the plant itself has no limit)
MAX_CHANNELS = 64
#: seed of the fixed plant structure (coupling matrix), so a rig of N channels is always the same plant
_STRUCTURE_SEED = 24512


def coupling_matrix(n: int) -> np.ndarray:
    """The fixed cross-coupling matrix of an n-channel plant.

    Parameters
    ----------
    n : int
        Channels.

    Returns
    -------
    ndarray
        n x n, zero diagonal, entries of random sign with magnitudes 0.5-4 %, each row's sum
        of magnitudes scaled to at most 0.3 (diagonal dominance).
    """
    rng = np.random.default_rng(_STRUCTURE_SEED + n)
    c = rng.uniform(0.005, 0.04, (n, n)) * rng.choice([-1.0, 1.0], (n, n))
    np.fill_diagonal(c, 0.0)
    rows = np.abs(c).sum(axis=1)
    return c * np.minimum(1.0, 0.3 / np.maximum(rows, 1e-12))[:, None]


class MultiChannelLinearRig(RigModel):
    """An N-channel well-conditioned linear plant (see the module docstring).

    Parameters
    ----------
    channels : int
        Drive/response channel pairs (>= 1).
    sample_rate : float
        Hz; the continuous dynamics are the same at any rate (bilinear, prewarped).
    noise_pct : float
        Transducer noise RMS in percent of a 5 kN nominal full scale (as the benign 3x3 rig).
    seed : int
        Seed of the noise.
    drive_limit, response_limit : float
        Interlock limits of every drive (N) and response (N) channel.
    """

    name = "linear"

    def __init__(self, *, channels: int = 24, sample_rate: float = 256.0, noise_pct: float = 0.02,
                 seed: Optional[int] = 0, drive_limit: float = 2.0e4, response_limit: float = 4.0e4) -> None:
        if isinstance(channels, bool) or not isinstance(channels, (int, np.integer)) or channels < 1:
            raise ValueError(f"channels must be an integer >= 1, got {channels!r}")
        if not (sample_rate > 0 and np.isfinite(sample_rate)):
            raise ValueError(f"sample_rate must be positive, got {sample_rate!r}")
        if noise_pct < 0:
            raise ValueError(f"noise_pct must be >= 0, got {noise_pct!r}")
        n = int(channels)
        self.sample_rate = float(sample_rate)
        self.drives = [ChannelSpec(f"drive_{i + 1:02d}", "N", float(drive_limit)) for i in range(n)]
        self.responses = [ChannelSpec(f"response_{i + 1:02d}", "N", float(response_limit)) for i in range(n)]
        k = np.arange(n)
        self.natural_hz = 18.0 + 12.0 * ((k * 7) % 13) / 12.0       # 18-30 Hz, spread over the channels
        self.damping = 0.5 + 0.15 * ((k * 5) % 11) / 10.0          # 0.5-0.65
        self.diagonal = [second_order(1.0, f, z, self.sample_rate) for f, z in zip(self.natural_hz, self.damping)]
        self.coupling_filter = second_order(1.0, 12.0, 0.4, self.sample_rate)
        self.coupling = coupling_matrix(n)
        self.noise_rms = noise_pct / 100.0 * 5000.0
        self.seed = seed
        self._rng = np.random.default_rng(seed)

    def start_playout(self, drive: np.ndarray, *, response_limits: bool = True) -> "MultiChannelPlayout":
        """Start a playout from rest (see :meth:`RigModel.start_playout`).

        Parameters
        ----------
        drive : ndarray
            samples x channels.
        response_limits : bool
            False: do not trip on response limits.

        Returns
        -------
        MultiChannelPlayout
            At sample 0.
        """
        return MultiChannelPlayout(self, drive, response_limits=response_limits)

    def noise(self, shape: tuple[int, int]) -> np.ndarray:
        """The next block of transducer noise (zeros without noise).

        Parameters
        ----------
        shape : tuple of int
            samples x channels.

        Returns
        -------
        ndarray
            Noise, N.
        """
        if self.noise_rms > 0:
            return self._rng.standard_normal(shape) * self.noise_rms
        return np.zeros(shape)

    def frequency_response(self, freqs: Sequence[float] | np.ndarray) -> np.ndarray:
        """The true FRF matrix of the plant.

        Parameters
        ----------
        freqs : array_like
            Frequencies, Hz.

        Returns
        -------
        ndarray
            len(freqs) x N x N, complex: diagonal D_m, off-diagonal C[m, a] H.
        """
        zinv = np.exp(-2j * np.pi * np.asarray(freqs, dtype=float) / self.sample_rate)

        def tf(ba: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
            b, a = ba
            return np.polyval(b[::-1], zinv) / np.polyval(a[::-1], zinv)

        g = tf(self.coupling_filter)[:, None, None] * self.coupling[None, :, :]
        for m, ba in enumerate(self.diagonal):
            g[:, m, m] = tf(ba)
        return g


class MultiChannelPlayout(Playout):
    """A playout on a :class:`MultiChannelLinearRig`: every filter's state carried between blocks."""

    model: MultiChannelLinearRig

    def __init__(self, rig: MultiChannelLinearRig, drive: np.ndarray, *, response_limits: bool = True) -> None:
        super().__init__(rig, drive, response_limits=response_limits)
        n = len(rig.drives)
        self.diagonal_state = [np.zeros(max(b.size, a.size) - 1) for b, a in rig.diagonal]
        b, a = rig.coupling_filter
        self.coupling_state = np.zeros((max(b.size, a.size) - 1, n))

    def _simulate_block(self, start: int, stop: int) -> tuple[np.ndarray, Optional[BlockTrip]]:
        """Own loops, the shared coupling path mixed by C, noise."""
        rig = self.model
        x = self.drive[start:stop]
        b, a = rig.coupling_filter
        h, self.coupling_state = lfilter(b, a, x, axis=0, zi=self.coupling_state)
        y = h @ rig.coupling.T
        for m, (bm, am) in enumerate(rig.diagonal):
            own, self.diagonal_state[m] = lfilter(bm, am, x[:, m], zi=self.diagonal_state[m])
            y[:, m] += own
        if rig.noise_rms > 0:
            y += rig.noise(y.shape)
        return y, None
