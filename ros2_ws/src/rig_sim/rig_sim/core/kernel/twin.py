"""The pure-Python twin of the C kernel: a line-by-line transcription of ``suspension_kernel.c``.

Used when no C compiler is available or ``RIG_SIM_PURE_PYTHON=1``; same results (a test
compares both on drives that reach the bump and rebound stops), about 45x slower.  Every
expression keeps the C code's order of operations, so a change to one is made to both.
"""
from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Optional, Sequence

import numpy as np

from .layout import LAYOUT

_NI = LAYOUT.ni


def _unpack(pvec: np.ndarray) -> SimpleNamespace:
    """The flat parameter vector as named floats (scalars) and 3-tuples (vectors)."""
    p = [float(v) for v in pvec]
    named: dict[str, object] = {name: p[i] for name, i in LAYOUT.scalars.items()}
    named.update({name: (p[i], p[i + 1], p[i + 2]) for name, i in LAYOUT.vectors.items()})
    return SimpleNamespace(**named)


def rig_tanh(x: float) -> float:
    """The kernel's ``rig_tanh``: 1 - 2 / (exp(2 x) + 1), exactly +-1 beyond |x| = 19.5."""
    if x > 19.5:
        return 1.0
    if x < -19.5:
        return -1.0
    return 1.0 - 2.0 / (math.exp(2.0 * x) + 1.0)


def _suspension(s: Sequence[float], P: SimpleNamespace, ds: list[float],
                b: Optional[Sequence[float]] = None) -> list[float]:
    """Forces of the suspension on the spindle (C ``corner_suspension``); sets ds[15].

    ``b``: the body attachment's displacement and velocity (corner axes), None = body fixed.
    """
    tanh = rig_tanh
    x, y, z, vx, vy, vz = s[0], s[1], s[2], s[3], s[4], s[5]
    if b is not None:
        x -= b[0]
        y -= b[1]
        z -= b[2]
        vx -= b[3]
        vy -= b[4]
        vz -= b[5]
    dxk = P.AX1 + 2.0 * P.AX2 * z
    dyk = P.AY1 + 2.0 * P.AY2 * z
    ex = x - (P.AX1 * z + P.AX2 * z * z)
    ey = y - (P.AY1 * z + P.AY2 * z * z)
    evx = vx - dxk * vz
    evy = vy - dyk * vz
    rx = P.KX * ex * (1.0 + (ex / P.EX0) * (ex / P.EX0)) + P.CX * evx
    ry = P.KY * ey * (1.0 + (ey / P.EY0) * (ey / P.EY0)) + P.CY * evy
    rz = P.W + P.KS * z
    d = z - P.GB
    if d > 0.0:
        d2 = d * d
        rz += P.KB2 * d2 + P.KB4 * d2 * d2
    d = -P.GR - z
    if d > 0.0:
        d2 = d * d
        rz -= P.KR2 * d2 + P.KR4 * d2 * d2
    vd = P.MR * vz
    tc, tr, tb, tf = tanh(vd / P.VKC), tanh(vd / P.VKR), tanh(vd / P.VB), tanh(vd / P.VF)
    fc = P.CCH * vd + (P.CCL - P.CCH) * P.VKC * tc
    fr = P.CRH * vd + (P.CRL - P.CRH) * P.VKR * tr
    w = 0.5 * (1.0 + tb)
    fs = w * fc + (1.0 - w) * fr + P.FF * tf
    if P.KM > 0.0:
        slope = (w * (P.CCH + (P.CCL - P.CCH) * (1.0 - tc * tc))
                 + (1.0 - w) * (P.CRH + (P.CRL - P.CRH) * (1.0 - tr * tr))
                 + 0.5 * (1.0 - tb * tb) / P.VB * (fc - fr) + P.FF * (1.0 - tf * tf) / P.VF)
        if slope < 0.1 * P.CCH:
            slope = 0.1 * P.CCH
        ds[15] = P.KM * (fs - s[15]) / slope
        fs = s[15]
    else:
        ds[15] = 0.0
    rz += P.MR * fs
    rz -= rx * dxk + ry * dyk
    return [rx, ry, rz]


def _deriv(s: list[float], u: list[float], P: SimpleNamespace, ds: list[float], aux: list[float]) -> None:
    """Time derivative of the continuous states with the valve command ``u`` held (C ``deriv``)."""
    _motion(s, u, P, _suspension(s, P, ds), ds, aux)


def _motion(s: Sequence[float], u: Sequence[float], P: SimpleNamespace, R: Sequence[float], ds: list[float],
            aux: list[float]) -> None:
    """Actuators and the spindle's motion under the suspension forces R (C ``corner_motion``)."""
    sqrt, tanh = math.sqrt, rig_tanh
    x, y, z, vx, vy, vz = s[0], s[1], s[2], s[3], s[4], s[5]
    Lx, Ly, Lz = P.L
    Sx = sqrt(Lx * Lx - y * y - z * z)
    Sy = sqrt(Ly * Ly - x * x - z * z)
    Sz = sqrt(Lz * Lz - x * x - y * y)
    J = ((1.0, y / Sx, z / Sx), (x / Sy, 1.0, z / Sy), (x / Sz, y / Sz, 1.0))
    q = (x + Lx - Sx, y + Ly - Sy, z + Lz - Sz)
    F = [0.0, 0.0, 0.0]
    fa = [0.0, 0.0, 0.0]
    for i in range(3):
        Ji = J[i]
        qd = Ji[0] * vx + Ji[1] * vy + Ji[2] * vz
        Pl = s[6 + i]
        sp = s[9 + i]
        spc = 1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp)
        dd = P.PS - tanh(sp / P.SU) * Pl
        Q = P.QR[i] * spc * (dd / sqrt(sqrt(dd * dd + P.EPSP * P.EPSP))) / P.SQDPR
        ds[6 + i] = P.KH[i] * (Q - P.A[i] * qd - P.CL[i] * Pl)
        ds[9 + i] = s[12 + i]
        wv = P.WV[i]
        ds[12 + i] = wv * wv * (u[i] - sp) - 2.0 * P.ZV * wv * s[12 + i]
        fa[i] = Pl * P.A[i] - P.CA * qd
        for j in range(3):
            F[j] += fa[i] * Ji[j]
        aux[9 + i] = q[i]
    for j in range(3):
        a = (F[j] - R[j]) / P.M[j]
        ds[j] = s[3 + j]
        ds[3 + j] = a
        aux[j] = a
        aux[3 + j] = P.MH * a + R[j] - (P.W if j == 2 else 0.0)
        aux[6 + j] = fa[j] - P.MP[j] * a


def _controller(c: Sequence[float], s: list[float], aux: Sequence[float], P: SimpleNamespace) -> list[float]:
    """The discrete PID between steps (anti-windup, C ``corner_pid``); returns the new valve command."""
    dt, AD = P.DT, P.AD
    unew = [0.0, 0.0, 0.0]
    for i in range(3):
        meas = aux[6 + i] if i < 2 else aux[9 + i]
        e = c[i] - meas
        dfl = AD * s[19 + i] + (1.0 - AD) * (-(meas - s[22 + i]) / dt)
        dc = (c[i] - s[28 + i]) / dt
        ur = P.KP[i] * e + s[16 + i] + P.KD[i] * dfl + P.KF[i] * dc
        if (-1.0 < ur < 1.0) or (ur >= 1.0 and e < 0.0) or (ur <= -1.0 and e > 0.0):
            s[16 + i] += P.KI[i] * e * dt
        unew[i] = 1.0 if ur > 1.0 else (-1.0 if ur < -1.0 else ur)
        s[19 + i] = dfl
        s[22 + i] = meas
        s[28 + i] = c[i]
    return unew


def _rk4(s: list[float], u: list[float], k1: list[float], P: SimpleNamespace) -> None:
    """One classical RK4 step of the continuous states, in place (k1 given)."""
    dt = P.DT
    k2, k3, k4 = [0.0] * _NI, [0.0] * _NI, [0.0] * _NI
    auxd = [0.0] * 12
    tmp = [s[i] + 0.5 * dt * k1[i] for i in range(_NI)]
    _deriv(tmp, u, P, k2, auxd)
    tmp = [s[i] + 0.5 * dt * k2[i] for i in range(_NI)]
    _deriv(tmp, u, P, k3, auxd)
    tmp = [s[i] + dt * k3[i] for i in range(_NI)]
    _deriv(tmp, u, P, k4, auxd)
    for i in range(_NI):
        s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


def _end_step(s: list[float], unew: Sequence[float], offset: int = 0) -> None:
    """Spool end stops, then the new valve command is held (C ``corner_end_step``), in place."""
    for i in range(3):
        j = offset + 9 + i
        if s[j] > 1.0:
            s[j] = 1.0
            if s[j + 3] > 0.0:
                s[j + 3] = 0.0
        if s[j] < -1.0:
            s[j] = -1.0
            if s[j + 3] < 0.0:
                s[j + 3] = 0.0
        s[offset + 25 + i] = unew[i]


def run_python(cmd: np.ndarray, pvec: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, int]:
    """Simulate ``cmd.shape[0]`` controller steps with the twin (the C ``rig_simulate``).

    Parameters
    ----------
    cmd : ndarray
        Commands, steps x 3 (N, N, m).
    pvec : ndarray
        The flat parameter vector.
    state : ndarray
        The state vector, updated in place.

    Returns
    -------
    out : ndarray
        steps x NOUT: spindle forces (N, preload removed), piston displacements (m).
    rc : int
        0, or 1 + the step at which the state became non-finite.
    """
    P = _unpack(pvec)
    s = [float(v) for v in state]
    n = cmd.shape[0]
    out = np.zeros((n, LAYOUT.nout))
    k1 = [0.0] * _NI
    aux = [0.0] * 12
    rc = 0
    for k, c in enumerate(np.asarray(cmd, dtype=np.float64).tolist()):
        u = s[25:28]
        _deriv(s, u, P, k1, aux)
        out[k, 0:3] = aux[3:6]
        out[k, 3:6] = aux[9:12]
        unew = _controller(c, s, aux, P)
        _rk4(s, u, k1, P)
        _end_step(s, unew)
        if not all(math.isfinite(v) for v in s[:_NI]):
            rc = k + 1
            break
    state[:] = s
    return out, rc
