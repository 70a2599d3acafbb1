"""The full-vehicle rig model: four McPherson corners on spindle actuators, coupled through the body.

A passenger car on a 12-channel spindle-coupled road simulator (MTS 329-class full-vehicle
rig): every spindle has the corner rig's three servo-hydraulic actuators under discrete PID
(longitudinal and lateral on their load cells, vertical on its LVDT) and the corner rig's
suspension (:mod:`rig_sim.core.suspension`, front values at FL/FR, rear values at RL/RR).  The
vehicle body is a rigid sprung mass that heaves, rolls and pitches (with its inertias) on four
elastomer isolators at its jacking points and is held in x, y and yaw by a restraint; each corner's suspension deflects with the spindle's motion
relative to the body at its corner point and reacts on the body there, and anti-roll bars
couple the left and right wheels of each axle, so what one corner does loads the others.

Channels (ISO 8855 vehicle axes, x forward, y left, z up), for each corner ``C`` of FL, FR, RL,
RR (in that order): drives ``C_Fx_cmd`` (N), ``C_Fy_cmd`` (N), ``C_Z_cmd`` (mm, + = jounce);
responses ``C_Fx_long``, ``C_Fy_lat``, ``C_Fz_vert`` (N, spindle forces on the hub, static
corner load removed), with the corner rig's transducer noise and acquisition low-pass.

The integrator is the C kernel ``kernel/vehicle_kernel.c`` (it includes the corner's
``suspension_kernel.c`` and calls its functions for every corner), or its pure-Python twin
(:mod:`rig_sim.core.kernel.vehicle_twin`).  Playouts are block-wise (:class:`VehiclePlayout`):
kernel, filter and noise state are carried, so blocks equal one call.  Equations, parameters
and measurements: ``docs/rig_model.md``, "The full-vehicle rig".
"""
from __future__ import annotations

import dataclasses
from typing import Any, Optional, Sequence

import numpy as np
from scipy import signal

from . import linearise as _lin
from .base import BlockTrip, ChannelSpec, Playout, RigModel
from .kernel import VEHICLE_LAYOUT, simulate_vehicle, vehicle_kernel_backend
from .suspension import SuspensionRig, interpolate_drive
from .vehicle_params import CORNERS, VehicleParams, vehicle_param_vector

__all__ = ["FullVehicleRig", "VehiclePlayout", "VehicleParams", "CORNERS"]

_NC = VEHICLE_LAYOUT.ncorner
_NOUT_CORNER = VEHICLE_LAYOUT.corner.nout
#: kernel output columns of the spindle forces (FL Fx Fy Fz, FR ...) and piston displacements
FORCE_COLUMNS = np.array([_NOUT_CORNER * c + i for c in range(_NC) for i in range(3)])
PISTON_COLUMNS = FORCE_COLUMNS + 3


def _per_channel(values: Sequence[float], name: str) -> np.ndarray:
    """Three values (every corner alike) or twelve (one per channel), as twelve."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 3:
        v = np.tile(v, _NC)
    if v.size != 3 * _NC:
        raise ValueError(f"{name} needs 3 values (every corner) or {3 * _NC}, got {v.size}")
    return v


class FullVehicleRig(RigModel):
    """A passenger car on a 12-channel spindle-coupled rig (see the module docstring).

    Parameters
    ----------
    noise_pct : float
        Transducer noise RMS per response, % of ``transducer_full_scale`` (as the corner rig).
    seed : int or None
        Seed of the noise generator (every playout draws fresh noise).
    sample_rate, controller_rate : float
        Drive-file rate and the rate of the PID controllers and the integrator [Hz]; the
        controller rate is an integer multiple of the sample rate.
    drive_limits, response_limits : sequence of float
        Interlock limits: 3 values (Fx N, Fy N, Z mm / Fx, Fy, Fz N) for every corner, or 12.
        Exceeding an actuator's stroke trips as well.
    transducer_full_scale : sequence of float
        Nominal full scale of each force transducer [N], 3 or 12 values.
    params : VehicleParams or dict, optional
        The vehicle (a dict: overrides of the defaults; ``front``/``rear`` may be dicts).
    backend : {None, "c", "python"}
        The integrator: None = the C kernel when it builds, else the twin.
    """

    name = "full_vehicle"

    def __init__(self, *, noise_pct: float = 0.01, seed: Optional[int] = 0, sample_rate: float = 256.0,
                 controller_rate: float = 2048.0, drive_limits: Sequence[float] = (12e3, 12e3, 110.0),
                 response_limits: Sequence[float] = (20e3, 20e3, 25e3),
                 transducer_full_scale: Sequence[float] = (25e3, 25e3, 25e3),
                 params: VehicleParams | dict | None = None, backend: Optional[str] = None) -> None:
        if noise_pct < 0:
            raise ValueError(f"noise_pct must be >= 0, got {noise_pct!r}")
        if params is None:
            params = VehicleParams()
        elif isinstance(params, dict):
            params = VehicleParams().replace(**params)
        self.params = params
        # one corner rig per corner: its parameter block and static equilibrium (and checks)
        self.corners = [SuspensionRig(noise_pct=0.0, seed=None, sample_rate=sample_rate,
                                      controller_rate=controller_rate, params=params.corner(c), backend=backend)
                        for c in CORNERS]
        first = self.corners[0]
        self.sample_rate, self.controller_rate = first.sample_rate, first.controller_rate
        self.upsample, self.dt = first.upsample, first.dt
        self.kernel = backend
        self.noise_pct = float(noise_pct)
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self.transducer_full_scale = _per_channel(transducer_full_scale, "transducer_full_scale")
        dl = _per_channel(drive_limits, "drive_limits")
        rl = _per_channel(response_limits, "response_limits")
        self.drives, self.responses = [], []
        for c, corner in enumerate(CORNERS):
            for i, (d, du, r) in enumerate((("Fx_cmd", "N", "Fx_long"), ("Fy_cmd", "N", "Fy_lat"),
                                            ("Z_cmd", "mm", "Fz_vert"))):
                self.drives.append(ChannelSpec(f"{corner}_{d}", du, float(dl[3 * c + i])))
                self.responses.append(ChannelSpec(f"{corner}_{r}", "N", float(rl[3 * c + i])))
        self.pvec = vehicle_param_vector(params, self.dt)
        self.x0 = np.concatenate([r.x0 for r in self.corners] + [np.zeros(6)])
        self.strokes = np.concatenate([np.asarray(params.corner(c).stroke, dtype=float) for c in CORNERS])
        front = params.front
        self.anti_alias_sos = signal.butter(int(front.aa_order), front.aa_cutoff, fs=self.controller_rate,
                                            output="sos")
        self._lin: Optional[tuple[np.ndarray, np.ndarray, np.ndarray]] = None

    @property
    def backend(self) -> str:
        """The integrator playouts use: ``"c"`` or ``"python (<why>)"``."""
        return "python (backend='python')" if self.kernel == "python" else vehicle_kernel_backend()

    @property
    def mm_columns(self) -> tuple[int, ...]:
        """The displacement drive channels (``*_Z_cmd``)."""
        return tuple(3 * c + 2 for c in range(_NC))

    def upsample_block(self, drive: np.ndarray, start: int, stop: int) -> np.ndarray:
        """Drive samples [start, stop) as controller-rate commands (N, N, m per corner).

        Parameters
        ----------
        drive : ndarray
            The whole drive, samples x 12.
        start, stop : int
            The block.

        Returns
        -------
        ndarray
            (stop - start) * upsample x 12 (see :func:`rig_sim.core.suspension.interpolate_drive`).
        """
        return interpolate_drive(drive, start, stop, self.upsample, self.mm_columns)

    def noise(self, n: int) -> np.ndarray:
        """The next samples of transducer noise (n x 12, N; zeros when ``noise_pct`` is 0).

        Parameters
        ----------
        n : int
            Samples.

        Returns
        -------
        ndarray
            n x 12.
        """
        if self.noise_pct == 0:
            return np.zeros((n, 3 * _NC))
        return self._rng.standard_normal((n, 3 * _NC)) * (self.noise_pct / 100.0 * self.transducer_full_scale)

    def start_playout(self, drive: np.ndarray, *, response_limits: bool = True) -> "VehiclePlayout":
        """Start a playout at the static equilibrium (see :meth:`RigModel.start_playout`).

        Parameters
        ----------
        drive : ndarray
            samples x 12.
        response_limits : bool
            False: do not trip on response limits.

        Returns
        -------
        VehiclePlayout
            At sample 0.
        """
        return VehiclePlayout(self, drive, response_limits=response_limits)

    def simulate_controller_rate(self, drive: np.ndarray, state: Optional[np.ndarray] = None,
                                 backend: Optional[str] = None) -> tuple[np.ndarray, np.ndarray, int]:
        """Run the kernel on a whole drive (no noise, no limits, no filter).

        Parameters
        ----------
        drive : ndarray
            samples x 12 (N, N, mm per corner).
        state : ndarray, optional
            Initial state (default: the static equilibrium).
        backend : {None, "c", "python"}
            The integrator (default: the rig's).

        Returns
        -------
        out : ndarray
            samples * upsample x 27: per corner spindle forces (N) and piston displacements
            (m), body heave (m), roll and pitch (rad).
        state : ndarray
            The final state.
        rc : int
            0, or 1 + the controller step where the state became non-finite.
        """
        drive = np.asarray(drive, dtype=float)
        cmd = self.upsample_block(drive, 0, drive.shape[0])
        st = (self.x0 if state is None else np.asarray(state, dtype=float)).copy()
        out, rc = simulate_vehicle(cmd, self.pvec, st, backend=backend or self.kernel)
        return out, st, rc

    def linearise(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Small-signal model at the static equilibrium, at the controller rate (cached).

        Returns
        -------
        A, B, C : ndarray
            x[j+1] = A x[j] + B c[j], y[j] = C x[j]; c the 12 commands (N, N, m per corner),
            y the 12 spindle forces (N).
        """
        if self._lin is None:
            self._lin = _lin.vehicle_state_space(self.pvec, self.x0)
        return self._lin

    def linear_response(self, drive: np.ndarray) -> np.ndarray:
        """Response of the linearised model (no noise, no limits).

        Parameters
        ----------
        drive : ndarray
            samples x 12.

        Returns
        -------
        ndarray
            samples x 12 spindle forces (N); see :func:`rig_sim.core.linearise.linear_response`.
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
            len(freqs) x 12 x 12, N/N and N/mm; see :func:`rig_sim.core.linearise.small_signal_frf`.
        """
        return _lin.small_signal_frf(self, freqs)

    def describe(self) -> dict[str, Any]:
        """Parameters and settings as a plain dict (for logs and reports).

        Returns
        -------
        dict
            The :class:`VehicleParams` fields (corners nested), noise, seed, rates, kernel.
        """
        d = dataclasses.asdict(self.params)
        d.update(noise_pct=self.noise_pct, seed=self.seed, sample_rate=self.sample_rate,
                 controller_rate=self.controller_rate, kernel=self.backend)
        return d


class VehiclePlayout(Playout):
    """A playout on the :class:`FullVehicleRig`: kernel, anti-alias filter and noise state carried."""

    model: FullVehicleRig

    def __init__(self, rig: FullVehicleRig, drive: np.ndarray, *, response_limits: bool = True) -> None:
        super().__init__(rig, drive, response_limits=response_limits)
        self.state = rig.x0.copy()
        self.filter_state = np.zeros((rig.anti_alias_sos.shape[0], 2, 3 * _NC))

    def _simulate_block(self, start: int, stop: int) -> tuple[np.ndarray, Optional[BlockTrip]]:
        """Kernel over the block, stroke check, anti-alias filter, decimation, noise."""
        rig = self.model
        L = rig.upsample
        out, rc = simulate_vehicle(rig.upsample_block(self.drive, start, stop), rig.pvec, self.state,
                                   backend=rig.kernel)
        trip = self._stroke_or_divergence(out, rc)
        forces = out[:, FORCE_COLUMNS] if trip is None else out[:trip[0] + 1, FORCE_COLUMNS]
        filtered, self.filter_state = signal.sosfilt(rig.anti_alias_sos, forces, axis=0, zi=self.filter_state)
        rows = filtered[::L]
        if trip is None:
            return rows + rig.noise(rows.shape[0]), None
        k = trip[0] // L
        rows = np.where(np.isfinite(rows[:k]), rows[:k], 0.0)
        return rows + rig.noise(k), (k, trip[1], trip[2])

    def _stroke_or_divergence(self, out: np.ndarray, rc: int) -> Optional[BlockTrip]:
        """The first controller step over an actuator's stroke or non-finite: (step, channel, reason)."""
        rig = self.model
        over = np.abs(out[:, PISTON_COLUMNS]) > rig.strokes
        if not (rc or over.any()):
            return None
        first_over = int(np.argwhere(over)[0][0]) if over.any() else -1
        if first_over >= 0 and (not rc or first_over <= rc - 1):
            c = int(np.argwhere(over[first_over])[0][0])
            return first_over, rig.drives[c].name, (f"actuator stroke +-{rig.strokes[c] * 1e3:g} mm exceeded "
                                                    f"({out[first_over, PISTON_COLUMNS[c]] * 1e3:.4g} mm)")
        return rc - 1, rig.drives[2].name, "simulation became non-finite"
