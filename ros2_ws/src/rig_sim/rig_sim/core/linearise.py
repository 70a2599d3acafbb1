"""Small-signal model of the kernel rigs about their static equilibrium (for tests and docs).

Central differences of the kernel's one-step map give x[j+1] = A x[j] + B c[j], y[j] = C x[j]
at the controller rate (the kernel is smooth at the equilibrium: the damper asymmetry,
friction and the valve sign are tanh-blended); from it the linear response to a drive and
the small-signal FRF from the drive file to the sampled response.  The suspension corner
(:func:`state_space`) and the full vehicle (:func:`vehicle_state_space`: the corner's steps
for each corner block, then the body's) share the rest.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
from scipy import signal

from .kernel import NSTATE, VEHICLE_LAYOUT, simulate, simulate_vehicle

#: central-difference steps per state (m, m/s, Pa, spool, spool rate, N, controller states)
_STATE_STEPS = np.array([1e-6] * 3 + [1e-5] * 3 + [1e2] * 3 + [1e-6] * 3 + [1e-3] * 3 + [1e-2] +
                        [1e-6] * 3 + [1e-3] * 3 + [1e-2, 1e-2, 1e-6] + [1e-6] * 3 + [1e-2, 1e-2, 1e-6])
#: central-difference steps per command (N, N, m)
_COMMAND_STEPS = np.array([1e-2, 1e-2, 1e-6])
#: the full vehicle's: every corner's, then the body's (heave m, roll, pitch rad, their rates)
_VEHICLE_STATE_STEPS = np.concatenate([np.tile(_STATE_STEPS, VEHICLE_LAYOUT.ncorner), [1e-6] * 3 + [1e-5] * 3])
_VEHICLE_COMMAND_STEPS = np.tile(_COMMAND_STEPS, VEHICLE_LAYOUT.ncorner)
#: the vehicle kernel's output columns of the twelve spindle forces
_VEHICLE_FORCES = np.array([VEHICLE_LAYOUT.corner.nout * c + i for c in range(VEHICLE_LAYOUT.ncorner) for i in range(3)])

Step = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _central_differences(step: Step, x0: np.ndarray, state_steps: np.ndarray,
                         command_steps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, B, C of a one-step map ``step(x, c) -> (next state, outputs)`` about ``x0``, c = 0."""
    n, m = x0.size, command_steps.size
    zero = np.zeros(m)
    ny = step(x0, zero)[1].size
    A, B, C = np.zeros((n, n)), np.zeros((n, m)), np.zeros((ny, n))
    for i in range(n):
        h = state_steps[i]
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        sp, yp = step(xp, zero)
        sm, ym = step(xm, zero)
        A[:, i] = (sp - sm) / (2 * h)
        C[:, i] = (yp - ym) / (2 * h)
    for i in range(m):
        cp, cm = zero.copy(), zero.copy()
        cp[i], cm[i] = command_steps[i], -command_steps[i]
        B[:, i] = (step(x0, cp)[0] - step(x0, cm)[0]) / (2 * command_steps[i])
    return A, B, C


def state_space(pvec: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The corner kernel's one-step map linearised about ``x0`` at zero command.

    Parameters
    ----------
    pvec : ndarray
        The flat parameter vector.
    x0 : ndarray
        The state to linearise about (the static equilibrium).

    Returns
    -------
    A, B, C : ndarray
        NSTATE x NSTATE, NSTATE x 3 (per N, N, m of command), 3 x NSTATE (spindle forces, N).
    """
    def step(x: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st = x.copy()
        out, _ = simulate(np.asarray(c, dtype=float).reshape(1, 3), pvec, st)
        return st, out[0, :3]

    if x0.size != NSTATE:
        raise ValueError(f"state of {x0.size} values, the corner kernel has {NSTATE}")
    return _central_differences(step, x0, _STATE_STEPS, _COMMAND_STEPS)


def vehicle_state_space(pvec: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The full-vehicle kernel's one-step map linearised about ``x0`` at zero command.

    Parameters
    ----------
    pvec : ndarray
        The vehicle's flat parameter vector.
    x0 : ndarray
        Its static equilibrium.

    Returns
    -------
    A, B, C : ndarray
        States x states, states x 12 (per N, N, m per corner), 12 x states (spindle forces, N).
    """
    def step(x: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st = x.copy()
        out, _ = simulate_vehicle(np.asarray(c, dtype=float).reshape(1, -1), pvec, st)
        return st, out[0, _VEHICLE_FORCES]

    return _central_differences(step, x0, _VEHICLE_STATE_STEPS, _VEHICLE_COMMAND_STEPS)


def linear_response(rig: Any, drive: np.ndarray) -> np.ndarray:
    """Response of the linearised rig to a drive (no noise, no limits).

    Parameters
    ----------
    rig : SuspensionRig or FullVehicleRig
        The rig (its :meth:`linearise`, upsampling and anti-alias filter are used).
    drive : ndarray
        samples x drive channels (N, N, mm per corner).

    Returns
    -------
    ndarray
        samples x response channels, spindle forces (N), interpolated, filtered and sampled as
        a playout is.
    """
    A, B, C = rig.linearise()
    drive = np.asarray(drive, dtype=float)
    cmd = rig.upsample_block(drive, 0, drive.shape[0])
    sys_d = signal.dlti(A, B, C, np.zeros((C.shape[0], B.shape[1])), dt=rig.dt)
    _, y, _ = signal.dlsim(sys_d, cmd)
    return signal.sosfilt(rig.anti_alias_sos, y, axis=0)[:: rig.upsample]


def small_signal_frf(rig: Any, freqs: np.ndarray) -> np.ndarray:
    """Small-signal FRF from the drive file to the sampled response.

    Parameters
    ----------
    rig : SuspensionRig or FullVehicleRig
        The rig.
    freqs : ndarray
        Frequencies, Hz.

    Returns
    -------
    ndarray
        len(freqs) x responses x drives, N/N and N/mm: linear interpolation x plant x
        anti-alias filter.
    """
    A, B, C = rig.linearise()
    f = np.asarray(freqs, dtype=float)
    zc = np.exp(2j * np.pi * f * rig.dt)
    G = np.empty((f.size, C.shape[0], B.shape[1]), dtype=complex)
    eye = np.eye(A.shape[0])
    _, haa = signal.sosfreqz(rig.anti_alias_sos, worN=f, fs=rig.controller_rate)
    L = rig.upsample
    w = np.pi * f / rig.controller_rate
    with np.errstate(invalid="ignore", divide="ignore"):
        tri = np.where(w == 0, 1.0, (np.sin(w * L) / np.sin(w)) ** 2 / L ** 2)
    for k in range(f.size):
        G[k] = C @ np.linalg.solve(zc[k] * eye - A, B) * haa[k] * tri[k]
    mm = [j for j, unit in enumerate(rig.drive_units) if unit == "mm"]
    G[:, :, mm] *= 1e-3   # per mm
    return G
