"""The pure-Python twin of the full-vehicle kernel: a line-by-line transcription of ``vehicle_kernel.c``.

It reuses the corner twin's pieces (:mod:`.twin`: suspension forces, actuators and motion, PID,
spool end stops) for the four corners and adds the body, as the C file reuses the corner's C
functions.  Used when no C compiler is available or ``RIG_SIM_PURE_PYTHON=1``; same results
(a test compares both), about 100x slower than the C kernel (below real time).  Every
expression keeps the C code's order of operations, so a change to one is made to both.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from .layout import VEHICLE_LAYOUT
from .twin import _controller, _end_step, _motion, _suspension, _unpack

__all__ = ["run_vehicle_python"]

_L = VEHICLE_LAYOUT
_NC, _NS, _NI = _L.ncorner, _L.corner.nstate, _L.corner.ni
_B0 = _NC * _NS          # index of the body states


def _unpack_vehicle(pvec: np.ndarray) -> tuple[list[SimpleNamespace], SimpleNamespace]:
    """The four corner blocks and the body block as named floats."""
    npc = _L.corner.npar
    corners = [_unpack(pvec[c * npc:(c + 1) * npc]) for c in range(_NC)]
    q = [float(v) for v in pvec[_L.body_offset:]]
    return corners, SimpleNamespace(**{name: q[i] for name, i in _L.body.items()})


def _corner_point(c: int, B: SimpleNamespace) -> tuple[float, float, float]:
    """Corner c's point on the body (x, y from the CG) and its side (C ``corner_point``)."""
    front, left = c < 2, c % 2 == 0
    xc = B.XF if front else -B.XR
    sg = 1.0 if left else -1.0
    yc = sg * 0.5 * (B.TF if front else B.TR)
    return xc, yc, sg


def _deriv(s: list[float], u: list[float], P: list[SimpleNamespace], B: SimpleNamespace, ds: list[float],
           aux: list[list[float]]) -> None:
    """Time derivative of the integrated states with the valve commands held (C ``vehicle_deriv``)."""
    bs = s[_B0:_B0 + 6]
    arm = B.ZA - B.ZRS
    R, zrel, dsc = [], [], []
    for c in range(_NC):
        xc, yc, sg = _corner_point(c, B)
        b = [arm * bs[2], sg * (-arm * bs[1]), bs[0] + yc * bs[1] - xc * bs[2],
             arm * bs[5], sg * (-arm * bs[4]), bs[3] + yc * bs[4] - xc * bs[5]]
        d = [0.0] * _NI
        R.append(_suspension(s[c * _NS:(c + 1) * _NS], P[c], d, b))
        dsc.append(d)
        zrel.append(s[c * _NS + 2] - b[2])
    fa = B.KAF * (zrel[0] - zrel[1])
    fb = B.KAR * (zrel[2] - zrel[3])
    R[0][2] += fa
    R[1][2] -= fa
    R[2][2] += fb
    R[3][2] -= fb
    fz = mx = my = 0.0
    for c in range(_NC):
        xc, yc, sg = _corner_point(c, B)
        _motion(s[c * _NS:(c + 1) * _NS], u[3 * c:3 * c + 3], P[c], R[c], dsc[c], aux[c])
        ds[c * _NS:c * _NS + _NI] = dsc[c]
        rz = R[c][2] - P[c].W
        fz += rz
        mx += yc * rz - arm * sg * R[c][1]
        my += arm * R[c][0] - xc * rz
    fz -= B.KBZ * bs[0] + B.CBZ * bs[3]
    mx -= B.KBX * bs[1] + B.CBX * bs[4]
    my -= B.KBY * bs[2] + B.CBY * bs[5]
    ds[_B0:_B0 + 6] = [bs[3], bs[4], bs[5], fz / B.BM, mx / B.BIXX, my / B.BIYY]


def _stage(s: list[float], k: list[float], h: float, tmp: list[float]) -> None:
    """tmp = s + h k on the integrated states (C ``vehicle_stage``)."""
    for c in range(_NC):
        for i in range(c * _NS, c * _NS + _NI):
            tmp[i] = s[i] + h * k[i]
    for i in range(_B0, _B0 + 6):
        tmp[i] = s[i] + h * k[i]


def _step(s: list[float], c12: list[float], P: list[SimpleNamespace], B: SimpleNamespace, o: np.ndarray) -> None:
    """One controller step of the vehicle, in place; writes the step's outputs into ``o``."""
    n = len(s)
    dt = P[0].DT
    u = [s[c * _NS + 25 + i] for c in range(_NC) for i in range(3)]
    k1, k2, k3, k4, tmp = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n, list(s)
    aux = [[0.0] * 12 for _ in range(_NC)]
    auxd = [[0.0] * 12 for _ in range(_NC)]
    _deriv(s, u, P, B, k1, aux)
    unew: list[float] = []
    for c in range(_NC):
        sg = 1.0 if c % 2 == 0 else -1.0
        a = aux[c]
        nout = _L.corner.nout
        o[nout * c:nout * c + 6] = [a[3], sg * a[4], a[5], a[9], a[10], a[11]]
        sc = s[c * _NS:(c + 1) * _NS]
        unew += _controller([c12[3 * c], sg * c12[3 * c + 1], c12[3 * c + 2]], sc, a, P[c])
        s[c * _NS:(c + 1) * _NS] = sc
    o[_L.nout - 3:] = s[_B0:_B0 + 3]
    _stage(s, k1, 0.5 * dt, tmp)
    _deriv(tmp, u, P, B, k2, auxd)
    _stage(s, k2, 0.5 * dt, tmp)
    _deriv(tmp, u, P, B, k3, auxd)
    _stage(s, k3, dt, tmp)
    _deriv(tmp, u, P, B, k4, auxd)
    for c in range(_NC):
        for i in range(c * _NS, c * _NS + _NI):
            s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        _end_step(s, unew[3 * c:3 * c + 3], c * _NS)
    for i in range(_B0, _B0 + 6):
        s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


def run_vehicle_python(cmd: np.ndarray, pvec: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, int]:
    """Simulate ``cmd.shape[0]`` controller steps with the twin (the C ``vehicle_simulate``).

    Parameters
    ----------
    cmd : ndarray
        Commands, steps x 12 (per corner FL FR RL RR: N, N, m; vehicle axes).
    pvec : ndarray
        The flat parameter vector (:func:`rig_sim.core.vehicle_params.vehicle_param_vector`).
    state : ndarray
        The state vector, updated in place.

    Returns
    -------
    out : ndarray
        steps x NOUT: per corner spindle forces (N) and piston displacements (m), body heave,
        roll, pitch.
    rc : int
        0, or 1 + the step at which the state became non-finite.
    """
    P, B = _unpack_vehicle(pvec)
    s = [float(v) for v in state]
    n = cmd.shape[0]
    out = np.zeros((n, _L.nout))
    rc = 0
    for k, c12 in enumerate(np.asarray(cmd, dtype=np.float64).tolist()):
        _step(s, c12, P, B, out[k])
        if not all(math.isfinite(v) for v in s):
            rc = k + 1
            break
    state[:] = s
    return out, rc
