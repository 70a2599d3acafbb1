"""The physically based suspension rig model: a McPherson corner on an MTS 329-class rig.

One corner of a spindle-coupled road simulator with a McPherson front suspension mounted on a
fixture.

Three servo-hydraulic actuators push the spindle adapter through swivel links:

* longitudinal (x, forward) actuator, closed-loop PID on its in-line load cell force,
* lateral (y, left) actuator, closed-loop PID on its in-line load cell force,
* vertical (z, up) actuator, closed-loop PID on its LVDT (piston displacement).

Each actuator has a two-stage servo-valve (second-order spool dynamics, spool stroke and valve
current saturation, turbulent orifice flow Q ~ x_v sqrt(P_s - sign(x_v) P_L)) and an oil column
(compressibility, cross-port leakage).  The specimen is the spindle/knuckle mass on a suspension
with a digressive, rebound/compression-asymmetric damper and strut friction acting through the
strut top mount (a Maxwell element), a progressive bump-stop, a rebound stop, progressive
bushings and the elastokinematic coupling of a McPherson corner (vertical travel moves the
wheel centre longitudinally and laterally).  The responses are the spindle forces measured by a
wheel-force-transducer-like load cell between adapter and hub, with the static preload
removed, band-limited by the acquisition's 8-pole low-pass and sampled at the drive-file rate,
plus transducer noise.

Channels (ISO 8855 axes: x forward, y left, z up):

=========== ==== =========================================================
drive        unit meaning
=========== ==== =========================================================
Fx_cmd       N    longitudinal actuator force command (load-cell control)
Fy_cmd       N    lateral actuator force command (load-cell control)
Z_cmd        mm   vertical actuator displacement command (LVDT control),
                  + = jounce (wheel up)
=========== ==== =========================================================

=========== ==== =========================================================
response     unit meaning
=========== ==== =========================================================
Fx_long      N    longitudinal spindle force on the hub, preload removed
Fy_lat       N    lateral spindle force on the hub, preload removed
Fz_vert      N    vertical spindle force on the hub (+ = upwards, i.e. a
                  road load), static corner load removed
=========== ==== =========================================================

The equations and the parameter table with sources are in ``docs/rig_model.md``; the
parameters are :class:`rig_sim.core.params.SuspensionParams`.

Speed: the fixed-step integrator (classical RK4 at the controller rate, the discrete PID
controller between steps) is the C kernel of :mod:`rig_sim.core.kernel`, compiled with the
system C compiler at first use and cached; without a compiler (or with
``RIG_SIM_PURE_PYTHON=1``) its pure-Python twin runs: identical results, about 45x slower.
A playout is simulated block by block (:class:`SuspensionPlayout`): the kernel state and the
anti-alias filter state are carried from block to block, so blocks equal one call.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Optional

import numpy as np
from scipy import signal

from . import linearise as _lin
from .base import BlockTrip, ChannelSpec, Playout, RigModel
from .kernel import NSTATE, kernel_backend, simulate
from .kernel.twin import rig_tanh
from .params import SuspensionParams, param_vector

__all__ = ["SuspensionParams", "SuspensionRig", "SuspensionPlayout", "kernel_backend", "interpolate_drive"]


def interpolate_drive(drive: np.ndarray, start: int, stop: int, upsample: int,
                      mm_columns: tuple[int, ...]) -> np.ndarray:
    """Drive samples [start, stop) as controller-rate commands, mm columns in m.

    Parameters
    ----------
    drive : ndarray
        The whole drive, samples x channels.
    start, stop : int
        The block.
    upsample : int
        Controller steps per drive sample.
    mm_columns : tuple of int
        The displacement channels (mm in the file, m for the kernel).

    Returns
    -------
    ndarray
        (stop - start) * upsample x channels: linear interpolation between file samples
        (towards sample ``stop`` when there is one, held at the last sample of the drive),
        exactly the rows of the whole drive's interpolation.
    """
    L = upsample
    end = min(stop + 1, drive.shape[0])
    t = np.arange(start * L, stop * L) / L
    idx = np.arange(start, end)
    cmd = np.empty(((stop - start) * L, drive.shape[1]))
    for c in range(drive.shape[1]):
        cmd[:, c] = np.interp(t, idx, drive[start:end, c])
    for c in mm_columns:
        cmd[:, c] *= 1e-3
    return cmd


class SuspensionRig(RigModel):
    """McPherson front corner on an MTS 329-class spindle-coupled rig (see module docstring).

    Parameters
    ----------
    noise_pct : float
        RMS of the white noise of each force transducer channel, in percent of its nominal full
        scale ``transducer_full_scale`` (default 0.01 % of 25 kN = 2.5 N RMS, i.e. about 0.2 % of
        a 1.2 kN RMS road channel: well below the 1 % ILC tolerance).  0 disables the noise.
    seed : int or None
        Seed of the noise generator.  Two rigs made with the same seed give identical responses
        to the same sequence of playouts; every playout draws fresh noise, as on a real rig.
    sample_rate : float
        Drive-file (and response) sample rate [Hz].
    controller_rate : float
        Rate of the discrete PID controllers and of the fixed-step integrator [Hz]; an integer
        multiple of ``sample_rate``.  The drive is linearly interpolated up to it, the responses
        are anti-alias filtered and decimated back.
    drive_limits, response_limits : tuple of float
        |drive| / |response| above these trip the interlock: (Fx N, Fy N, Z mm) and
        (Fx N, Fy N, Fz N, dynamic part).  Exceeding an actuator's stroke trips it as well.
    transducer_full_scale : tuple of float
        Nominal full scale of each force transducer [N] (the noise's reference).
    params : SuspensionParams or dict, optional
        The physical parameters (or a dict of overrides of the defaults).
    backend : {None, "c", "python"}
        The integrator: None = the C kernel when it builds, else the twin.
    """

    name = "suspension"

    def __init__(self, *, noise_pct: float = 0.01, seed: Optional[int] = 0, sample_rate: float = 256.0,
                 controller_rate: float = 2048.0,
                 drive_limits: tuple[float, float, float] = (12e3, 12e3, 110.0),
                 response_limits: tuple[float, float, float] = (20e3, 20e3, 25e3),
                 transducer_full_scale: tuple[float, float, float] = (25e3, 25e3, 25e3),
                 params: SuspensionParams | dict | None = None, backend: Optional[str] = None) -> None:
        if not (sample_rate > 0 and math.isfinite(sample_rate)):
            raise ValueError(f"sample_rate must be positive, got {sample_rate!r}")
        ratio = controller_rate / sample_rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"controller_rate {controller_rate:g} Hz must be an integer multiple of "
                             f"sample_rate {sample_rate:g} Hz")
        if noise_pct < 0:
            raise ValueError(f"noise_pct must be >= 0, got {noise_pct!r}")
        if backend not in (None, "c", "python"):
            raise ValueError(f"backend must be None, 'c' or 'python', got {backend!r}")
        if params is None:
            params = SuspensionParams()
        elif isinstance(params, dict):
            params = SuspensionParams(**params)
        self.params = params
        self.sample_rate = float(sample_rate)
        self.controller_rate = float(controller_rate)
        self.upsample = int(round(ratio))
        self.noise_pct = float(noise_pct)
        self.seed = seed
        self.kernel = backend
        self.transducer_full_scale = np.asarray(transducer_full_scale, dtype=float)
        self._rng = np.random.default_rng(seed)
        self.drives = [ChannelSpec("Fx_cmd", "N", float(drive_limits[0])),
                       ChannelSpec("Fy_cmd", "N", float(drive_limits[1])),
                       ChannelSpec("Z_cmd", "mm", float(drive_limits[2]))]
        self.responses = [ChannelSpec("Fx_long", "N", float(response_limits[0])),
                          ChannelSpec("Fy_lat", "N", float(response_limits[1])),
                          ChannelSpec("Fz_vert", "N", float(response_limits[2]))]
        self.dt = 1.0 / self.controller_rate
        self.pvec = param_vector(params, self.dt)
        self.anti_alias_sos = signal.butter(int(params.aa_order), params.aa_cutoff, fs=self.controller_rate,
                                            output="sos")
        self.x0 = self._equilibrium()
        self._lin: Optional[tuple[np.ndarray, np.ndarray, np.ndarray]] = None

    @property
    def backend(self) -> str:
        """The integrator playouts use: ``"c"`` or ``"python (<why>)"``."""
        return "python (backend='python')" if self.kernel == "python" else kernel_backend()

    # ---------------------------------------------------------------- internals
    def _equilibrium(self) -> np.ndarray:
        """Static equilibrium at zero command: the vertical actuator carries the corner load."""
        p = self.params
        s = np.zeros(NSTATE)
        Az = p.piston_area[2]
        P0 = p.static_load / Az
        s[8] = P0
        # valve opening that supplies the leakage at P0 (Newton on the orifice equation)
        sp = 0.0
        for _ in range(50):
            f = self._flow(2, sp, P0) - p.leakage[2] * P0
            h = 1e-7
            df = (self._flow(2, sp + h, P0) - self._flow(2, sp - h, P0)) / (2 * h)
            sp -= f / df
        s[11] = sp
        s[18] = sp            # integrator holds the valve there
        s[27] = sp            # held valve command
        return s

    def _flow(self, i: int, sp: float, P: float) -> float:
        """Valve flow of actuator ``i`` at spool ``sp`` and load pressure ``P`` (the orifice law)."""
        p = self.params
        dd = p.supply_pressure - rig_tanh(sp / p.valve_underlap) * P
        return p.valve_rated_flow[i] * sp * dd / math.sqrt(math.sqrt(dd * dd + p.orifice_eps ** 2)) \
            / math.sqrt(p.valve_rated_drop)

    def upsample_block(self, drive: np.ndarray, start: int, stop: int) -> np.ndarray:
        """Drive samples [start, stop) (N, N, mm) as controller-rate commands (N, N, m).

        Parameters
        ----------
        drive : ndarray
            The whole drive, samples x 3.
        start, stop : int
            The block.

        Returns
        -------
        ndarray
            (stop - start) * upsample x 3: linear interpolation between file samples (towards
            sample ``stop`` when there is one, held at the last sample of the drive), exactly
            the rows of the whole drive's interpolation.
        """
        return interpolate_drive(drive, start, stop, self.upsample, (2,))

    def noise(self, n: int) -> np.ndarray:
        """The next samples of transducer noise from the rig's generator.

        Parameters
        ----------
        n : int
            Samples.

        Returns
        -------
        ndarray
            n x 3, N (zeros when ``noise_pct`` is 0).
        """
        if self.noise_pct == 0:
            return np.zeros((n, 3))
        sigma = self.noise_pct / 100.0 * self.transducer_full_scale
        return self._rng.standard_normal((n, 3)) * sigma

    # ---------------------------------------------------------------- simulation
    def start_playout(self, drive: np.ndarray, *, response_limits: bool = True) -> "SuspensionPlayout":
        """Start a playout at the static equilibrium (see :meth:`RigModel.start_playout`).

        Parameters
        ----------
        drive : ndarray
            samples x drive channels.
        response_limits : bool
            False: do not trip on response limits.

        Returns
        -------
        SuspensionPlayout
            At sample 0.
        """
        return SuspensionPlayout(self, drive, response_limits=response_limits)

    def simulate_controller_rate(self, drive: np.ndarray, state: Optional[np.ndarray] = None,
                                 backend: Optional[str] = None) -> tuple[np.ndarray, np.ndarray, int]:
        """Run the kernel on a whole drive (no noise, no limits, no filter).

        Parameters
        ----------
        drive : ndarray
            samples x 3 (N, N, mm).
        state : ndarray, optional
            Initial state (default: the static equilibrium).
        backend : {None, "c", "python"}
            The integrator (default: the rig's).

        Returns
        -------
        out : ndarray
            samples * upsample x 6: spindle forces (N), piston displacements (m).
        state : ndarray
            The final state.
        rc : int
            0, or 1 + the controller step where the state became non-finite.
        """
        drive = np.asarray(drive, dtype=float)
        cmd = self.upsample_block(drive, 0, drive.shape[0])
        st = (self.x0 if state is None else np.asarray(state, dtype=float)).copy()
        out, rc = simulate(cmd, self.pvec, st, backend=backend or self.kernel)
        return out, st, rc

    # ---------------------------------------------------------------- linearisation
    def linearise(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Small-signal model at the static equilibrium, at the controller rate (cached).

        Returns
        -------
        A, B, C : ndarray
            x[j+1] = A x[j] + B c[j], y[j] = C x[j], c in (N, N, m), y the spindle forces (N).
        """
        if self._lin is None:
            self._lin = _lin.state_space(self.pvec, self.x0)
        return self._lin

    def linear_response(self, drive: np.ndarray) -> np.ndarray:
        """Response of the linearised model (no noise, no limits).

        Parameters
        ----------
        drive : ndarray
            samples x 3 (N, N, mm).

        Returns
        -------
        ndarray
            samples x 3 spindle forces (N); see :func:`rig_sim.core.linearise.linear_response`.
        """
        return _lin.linear_response(self, drive)

    def small_signal_frf(self, freqs: np.ndarray) -> np.ndarray:
        """Small-signal FRF from the drive file to the sampled response.

        Parameters
        ----------
        freqs : ndarray
            Frequencies, Hz.

        Returns
        -------
        ndarray
            len(freqs) x 3 x 3, N/N and N/mm; see :func:`rig_sim.core.linearise.small_signal_frf`.
        """
        return _lin.small_signal_frf(self, freqs)

    def describe(self) -> dict[str, Any]:
        """Parameters and settings as a plain dict (for logs and reports).

        Returns
        -------
        dict
            The :class:`SuspensionParams` fields, noise, seed, rates and the kernel backend.
        """
        d = dataclasses.asdict(self.params)
        d.update(noise_pct=self.noise_pct, seed=self.seed, sample_rate=self.sample_rate,
                 controller_rate=self.controller_rate, kernel=self.backend)
        return d


class SuspensionPlayout(Playout):
    """A playout on the :class:`SuspensionRig`: kernel state and anti-alias filter state carried."""

    model: SuspensionRig

    def __init__(self, rig: SuspensionRig, drive: np.ndarray, *, response_limits: bool = True) -> None:
        super().__init__(rig, drive, response_limits=response_limits)
        self.state = rig.x0.copy()
        self.filter_state = np.zeros((rig.anti_alias_sos.shape[0], 2, 3))

    def _simulate_block(self, start: int, stop: int) -> tuple[np.ndarray, Optional[BlockTrip]]:
        """Kernel over the block, stroke check, anti-alias filter, decimation, noise."""
        rig = self.model
        L = rig.upsample
        out, rc = simulate(rig.upsample_block(self.drive, start, stop), rig.pvec, self.state, backend=rig.kernel)
        trip = self._stroke_or_divergence(out, rc)
        if trip is not None:
            out = out[:trip[0] + 1]
        filtered, self.filter_state = signal.sosfilt(rig.anti_alias_sos, out[:, :3], axis=0, zi=self.filter_state)
        if trip is None:
            rows = filtered[::L]
            return rows + rig.noise(rows.shape[0]), None
        k = trip[0] // L
        rows = filtered[::L][:k]
        rows = np.where(np.isfinite(rows), rows, 0.0)
        return rows + rig.noise(k), (k, trip[1], trip[2])

    def _stroke_or_divergence(self, out: np.ndarray, rc: int) -> Optional[BlockTrip]:
        """The first controller step of the block over an actuator's stroke, or non-finite.

        Returns (that step, the drive channel, the reason), or None.
        """
        rig = self.model
        strokes = np.asarray(rig.params.stroke)
        over = np.abs(out[:, 3:6]) > strokes
        if not (rc or over.any()):
            return None
        first_over = int(np.argwhere(over)[0][0]) if over.any() else -1
        j = first_over if first_over >= 0 else rc - 1
        if rc and first_over >= 0:
            j = min(j, rc - 1)
        if first_over >= 0 and j == first_over:
            c = int(np.argwhere(over[j])[0][0])
            return j, rig.drives[c].name, (f"actuator stroke +-{strokes[c] * 1e3:g} mm exceeded "
                                           f"({out[j, 3 + c] * 1e3:.4g} mm)")
        return j, rig.drives[2].name, "simulation became non-finite"
