"""The linear rig presets: a matrix of discrete transfer functions (``linear``, ``published``).

``published`` is the paper's 3x3 model (eqs 30-38); ``linear`` a benign, well-conditioned
closed-loop plant for tests and as a reference.

The published model, taken as printed, has defects (see docs and ../shared/DESIGN.md):
G31, G22 and G32 have poles outside the unit circle (|p| = 1.275, 1.597, 1.376), so a
literal simulation diverges. This preset reflects every unstable pole p -> 1/conj(p)
and rescales the element by |p| per reflected pole, which keeps the magnitude response
exactly and changes only the phase. The sample rate is not stated in the paper; 256 Hz
places its resonances near 15-21 Hz. G12 has a huge low-frequency gain and G22 is tiny,
so the matrix is ill-conditioned below a few Hz.
"""
from __future__ import annotations

from typing import Mapping, Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import cont2discrete, lfilter

from .base import BlockTrip, ChannelSpec, Playout, RigModel

#: (response, drive) -> (numerator, denominator) in descending powers of z
TransferMatrix = Mapping[tuple[int, int], tuple[ArrayLike, ArrayLike]]

# (numerator, denominator) in descending powers of z; row = response, column = drive.
PUBLISHED_TF: dict[tuple[int, int], tuple[list[float], list[float]]] = {
    (0, 0): ([4.336e-5, 5.515e-3, -1.021e-2, 5.121e-3], [1, -4.372, 7.908, -7.392, 3.575, -0.7183]),
    (1, 0): ([-0.00305, 0.009423, -0.008697, 0.002325], [1, -3.571, 4.837, -2.952, 0.6863]),
    (2, 0): ([-0.04819, 0.1155, -0.1235, 0.05019], [1, -1.345, 0.6594, 0.9621, -0.223, -0.4349]),
    (0, 1): ([-0.0003999, -0.001462, -0.007173, -0.005307], [1, -2.022, 0.448, 1.567, -1.327, 0.3343]),
    (1, 1): ([-1.236e-2, 4.142e-2, -2.642e-2, -2.347e-3], [1, -2.361, 1.065, 1.456, -1.633, -0.4731]),
    (2, 1): ([-0.01252, -0.0125, 0.03551, -0.01942], [1, -1.703, 1.353, 0.832, -0.7277, -0.08502]),
    (0, 2): ([-3469, 7010, -3541], [1, -3.519, 4.849, -3.094, 0.7657]),
    (1, 2): ([7925, -27540, 19530], [1, -1.618, -0.1095, 1.635, -0.8681]),
    (2, 2): ([2889, 16400, -14370], [1, -3.061, 3.902, -2.378, 0.6038]),
}


def _as_lfilter(num: ArrayLike, den: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Descending powers of z (num of lower degree) -> coefficients in z^-1 for lfilter."""
    n = np.asarray(num, dtype=np.float64)
    a = np.asarray(den, dtype=np.float64)
    return np.concatenate([np.zeros(a.size - n.size), n]), a


def stabilise(num: Sequence[float], den: Sequence[float]) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Reflect poles outside the unit circle, p -> 1/conj(p), keeping |H(e^jw)|.

    For a pole p, |e^jw - p| = |p| |e^jw - 1/conj(p)|, so the element is multiplied by
    |p| per reflected pole.

    Parameters
    ----------
    num, den : sequence of float
        The transfer function in descending powers of z.

    Returns
    -------
    num, den : ndarray
        The stabilised transfer function.
    reflected : list of float
        The moduli of the poles reflected.
    """
    b = np.asarray(num, dtype=np.float64)
    poles = np.roots(np.asarray(den, dtype=np.float64))
    reflected = [float(abs(p)) for p in poles if abs(p) > 1.0]
    gain = 1.0
    new_poles = []
    for p in poles:
        if abs(p) > 1.0:
            new_poles.append(1.0 / np.conj(p))
            gain *= abs(p)
        else:
            new_poles.append(p)
    a = np.real(np.poly(new_poles))
    return b * gain, a, reflected


class LinearRig(RigModel):
    """A rig that is a matrix of discrete transfer functions, with optional transducer noise.

    Parameters
    ----------
    tf : dict
        (response, drive) -> (numerator, denominator) in descending powers of z.
    drives, responses : list of ChannelSpec
        The channels.
    sample_rate : float
        Hz.
    noise_rms : float or sequence of float
        Noise RMS per response channel.
    seed : int
        Seed of the noise.
    """

    name = "linear"

    def __init__(self, tf: TransferMatrix, *,
                 drives: list[ChannelSpec], responses: list[ChannelSpec], sample_rate: float = 256.0,
                 noise_rms: Sequence[float] | float = 0.0, seed: int = 0) -> None:
        self.sample_rate = float(sample_rate)
        self.drives = drives
        self.responses = responses
        self.filters = {key: _as_lfilter(*val) for key, val in tf.items()}
        self.noise_rms = np.broadcast_to(np.asarray(noise_rms, dtype=np.float64), (len(responses),))
        self.seed = seed
        self._rng = np.random.default_rng(seed)

    def start_playout(self, drive: np.ndarray, *, response_limits: bool = True) -> "LinearPlayout":
        """Start a playout from rest (see :meth:`RigModel.start_playout`).

        Parameters
        ----------
        drive : ndarray
            samples x drive channels.
        response_limits : bool
            False: do not trip on response limits.

        Returns
        -------
        LinearPlayout
            At sample 0.
        """
        return LinearPlayout(self, drive, response_limits=response_limits)

    def noise(self, shape: tuple[int, int]) -> np.ndarray:
        """The next block of transducer noise from the rig's generator.

        Parameters
        ----------
        shape : tuple of int
            samples x response channels.

        Returns
        -------
        ndarray
            Noise (zeros without noise).
        """
        if np.any(self.noise_rms > 0):
            return self._rng.standard_normal(shape) * self.noise_rms[None, :]
        return np.zeros(shape)

    def frequency_response(self, freqs: np.ndarray) -> np.ndarray:
        """The true FRF matrix of the linear model.

        Parameters
        ----------
        freqs : ndarray
            Frequencies, Hz.

        Returns
        -------
        ndarray
            len(freqs) x responses x drives, complex.
        """
        zinv = np.exp(-2j * np.pi * np.asarray(freqs) / self.sample_rate)
        g = np.zeros((len(freqs), len(self.responses), len(self.drives)), dtype=np.complex128)
        for (m, a), (b, den) in self.filters.items():
            g[:, m, a] = np.polyval(b[::-1], zinv) / np.polyval(den[::-1], zinv)
        return g


class LinearPlayout(Playout):
    """A playout on a :class:`LinearRig`: every transfer function's filter state carried."""

    model: LinearRig

    def __init__(self, rig: LinearRig, drive: np.ndarray, *, response_limits: bool = True) -> None:
        super().__init__(rig, drive, response_limits=response_limits)
        self.filter_state = {key: np.zeros(max(b.size, a.size) - 1) for key, (b, a) in rig.filters.items()}

    def _simulate_block(self, start: int, stop: int) -> tuple[np.ndarray, Optional[BlockTrip]]:
        """Sum of the filtered drive channels over the block, plus noise."""
        rig = self.model
        x = self.drive[start:stop]
        y = np.zeros((stop - start, len(rig.responses)))
        for (m, a), (b, den) in rig.filters.items():
            out, self.filter_state[(m, a)] = lfilter(b, den, x[:, a], zi=self.filter_state[(m, a)])
            y[:, m] += out
        if np.any(rig.noise_rms > 0):
            y += rig.noise(y.shape)
        return y, None


def published_rig(*, sample_rate: float = 256.0, noise_pct: float = 0.05, seed: int = 0) -> LinearRig:
    """The paper's 3x3 model (eqs 30-38) with its unstable poles reflected (see module doc).

    Parameters
    ----------
    sample_rate : float
        Hz (not stated in the paper; 256 Hz places its resonances near 15-21 Hz).
    noise_pct : float
        Transducer noise RMS in percent of a 5 kN nominal full scale.
    seed : int
        Seed of the noise.

    Returns
    -------
    LinearRig
        Drives: longitudinal force, lateral force (N), vertical displacement (mm); responses:
        the three spindle forces (N).
    """
    tf = {}
    for key, (num, den) in PUBLISHED_TF.items():
        b, a, _ = stabilise(num, den)
        tf[key] = (b, a)
    # The printed gains are far from unity for the force loops (|G11| ~ 0.05-0.5,
    # |G22| ~ 0.003-0.13), so the drive "units" of this preset are model units and the
    # limits are wide; the vertical drive gains 1e4-1e6 N per unit.
    return _three_axis_rig("published", tf, (2.0e5, 2.0e5, 1.0), (1.0e6, 1.0e6, 1.0e6), sample_rate, noise_pct, seed)


def _three_axis_rig(name: str, tf: TransferMatrix,
                    drive_limits: Sequence[float], response_limits: Sequence[float], sample_rate: float,
                    noise_pct: float, seed: int) -> LinearRig:
    """A LinearRig with the suite's channels: drives Fx, Fy (N), Z (mm); spindle forces (N)."""
    drives = [ChannelSpec(n, u, lim) for (n, u), lim in
              zip((("drive_Fx", "N"), ("drive_Fy", "N"), ("drive_Z", "mm")), drive_limits)]
    responses = [ChannelSpec(n, "N", lim) for n, lim in zip(("Fx_long", "Fy_lat", "Fz_vert"), response_limits)]
    rig = LinearRig(tf, drives=drives, responses=responses, sample_rate=sample_rate,
                    noise_rms=noise_pct / 100.0 * 5000.0, seed=seed)
    rig.name = name
    return rig


def second_order(gain: float, f_n: float, zeta: float, fs: float,
                  f_zero: Optional[float] = None) -> tuple[np.ndarray, np.ndarray]:
    """A discrete second-order element: gain * wn^2 (1 + s/wz) / (s^2 + 2 zeta wn s + wn^2), bilinear.

    Parameters
    ----------
    gain : float
        Static gain.
    f_n, zeta : float
        Natural frequency (Hz) and damping ratio.
    fs : float
        Sample rate, Hz.
    f_zero : float, optional
        Frequency of a zero (Hz); None for none.

    Returns
    -------
    b, a : ndarray
        Numerator and denominator in powers of z^-1 (for ``lfilter``).
    """
    wn = 2 * np.pi * f_n
    num = [gain * wn ** 2] if f_zero is None else [gain * wn ** 2 / (2 * np.pi * f_zero), gain * wn ** 2]
    den = [1.0, 2 * zeta * wn, wn ** 2]
    b, a, _ = cont2discrete((num, den), 1.0 / fs, method="bilinear", alpha=0.5)
    return np.ravel(b), np.ravel(a)


def benign_linear_rig(*, sample_rate: float = 256.0, noise_pct: float = 0.02, seed: int = 0) -> LinearRig:
    """A well-conditioned linear 3x3 closed-loop rig for tests and as a reference.

    Force loops (longitudinal, lateral) track with unity static gain and a 25/22 Hz
    closed-loop bandwidth; the displacement loop drives the vertical spindle force through
    a 60 N/mm suspension rate with a 12 Hz wheel-hop resonance; couplings are 5-20 % with
    their own dynamics. Not a physical model: a linear plant on which every method looks good.

    Parameters
    ----------
    sample_rate : float
        Hz.
    noise_pct : float
        Transducer noise RMS in percent of a 5 kN nominal full scale.
    seed : int
        Seed of the noise.

    Returns
    -------
    LinearRig
        Drives ``drive_Fx``, ``drive_Fy`` (N), ``drive_Z`` (mm); responses the spindle forces (N).
    """
    fs = sample_rate
    tf = {
        (0, 0): second_order(1.0, 25.0, 0.6, fs),
        (1, 1): second_order(1.0, 22.0, 0.55, fs),
        (2, 2): second_order(60.0, 12.0, 0.25, fs),
        (0, 1): second_order(0.08, 18.0, 0.4, fs),
        (1, 0): second_order(0.10, 20.0, 0.4, fs),
        (0, 2): second_order(3.0, 12.0, 0.3, fs),
        (1, 2): second_order(2.0, 14.0, 0.3, fs),
        (2, 0): second_order(0.15, 16.0, 0.4, fs),
        (2, 1): second_order(0.05, 19.0, 0.4, fs),
    }
    return _three_axis_rig("linear", tf, (2.0e4, 2.0e4, 200.0), (4.0e4, 4.0e4, 6.0e4), sample_rate, noise_pct, seed)
