"""Small-signal model of the suspension rig about its static equilibrium (for tests and docs).

Central differences of the kernel's one-step map give x[j+1] = A x[j] + B c[j], y[j] = C x[j]
at the controller rate (the kernel is smooth at the equilibrium: the damper asymmetry,
friction and the valve sign are tanh-blended); from it the linear response to a drive and
the small-signal FRF from the drive file to the sampled response.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from scipy import signal

from .kernel import NSTATE, simulate

#: central-difference steps per state (m, m/s, Pa, spool, spool rate, N, controller states)
_STATE_STEPS = np.array([1e-6] * 3 + [1e-5] * 3 + [1e2] * 3 + [1e-6] * 3 + [1e-3] * 3 + [1e-2] +
                        [1e-6] * 3 + [1e-3] * 3 + [1e-2, 1e-2, 1e-6] + [1e-6] * 3 + [1e-2, 1e-2, 1e-6])
#: central-difference steps per command (N, N, m)
_COMMAND_STEPS = np.array([1e-2, 1e-2, 1e-6])


def state_space(pvec: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's one-step map linearised about ``x0`` at zero command.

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

    A = np.zeros((NSTATE, NSTATE))
    C = np.zeros((3, NSTATE))
    for i in range(NSTATE):
        h = _STATE_STEPS[i]
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        sp, yp = step(xp, np.zeros(3))
        sm, ym = step(xm, np.zeros(3))
        A[:, i] = (sp - sm) / (2 * h)
        C[:, i] = (yp - ym) / (2 * h)
    B = np.zeros((NSTATE, 3))
    for i in range(3):
        cp, cm = np.zeros(3), np.zeros(3)
        cp[i], cm[i] = _COMMAND_STEPS[i], -_COMMAND_STEPS[i]
        B[:, i] = (step(x0, cp)[0] - step(x0, cm)[0]) / (2 * _COMMAND_STEPS[i])
    return A, B, C


def linear_response(rig: Any, drive: np.ndarray) -> np.ndarray:
    """Response of the linearised rig to a drive (no noise, no limits).

    Parameters
    ----------
    rig : SuspensionRig
        The rig (its :meth:`linearise`, upsampling and anti-alias filter are used).
    drive : ndarray
        samples x 3 (N, N, mm).

    Returns
    -------
    ndarray
        samples x 3 spindle forces (N), interpolated, filtered and sampled as a playout is.
    """
    A, B, C = rig.linearise()
    drive = np.asarray(drive, dtype=float)
    cmd = rig.upsample_block(drive, 0, drive.shape[0])
    sys_d = signal.dlti(A, B, C, np.zeros((3, 3)), dt=rig.dt)
    _, y, _ = signal.dlsim(sys_d, cmd)
    return signal.sosfilt(rig.anti_alias_sos, y, axis=0)[:: rig.upsample]


def small_signal_frf(rig: Any, freqs: np.ndarray) -> np.ndarray:
    """Small-signal FRF from the drive file to the sampled response.

    Parameters
    ----------
    rig : SuspensionRig
        The rig.
    freqs : ndarray
        Frequencies, Hz.

    Returns
    -------
    ndarray
        len(freqs) x 3 responses x 3 drives, N/N and N/mm: linear interpolation x plant x
        anti-alias filter.
    """
    A, B, C = rig.linearise()
    f = np.asarray(freqs, dtype=float)
    zc = np.exp(2j * np.pi * f * rig.dt)
    G = np.empty((f.size, 3, 3), dtype=complex)
    eye = np.eye(NSTATE)
    _, haa = signal.sosfreqz(rig.anti_alias_sos, worN=f, fs=rig.controller_rate)
    L = rig.upsample
    w = np.pi * f / rig.controller_rate
    with np.errstate(invalid="ignore", divide="ignore"):
        tri = np.where(w == 0, 1.0, (np.sin(w * L) / np.sin(w)) ** 2 / L ** 2)
    for k in range(f.size):
        G[k] = C @ np.linalg.solve(zc[k] * eye - A, B) * haa[k] * tri[k]
    G[:, :, 2] *= 1e-3   # per mm
    return G
