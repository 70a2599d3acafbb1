"""The suspension rig's physical parameters and the flat parameter vector the kernel reads.

:class:`SuspensionParams` holds every physical value (SI units; sources and reasoning in
``docs/rig_model.md``); :func:`param_vector` turns it into the flat float64 vector laid out
as ``kernel/suspension_kernel.c`` defines (``#define NAME p[i]``), by name.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .kernel.layout import LAYOUT, KernelLayout

__all__ = ["SuspensionParams", "param_vector", "kernel_values"]


@dataclass
class SuspensionParams:
    """Physical parameters, SI units (m, kg, s, N, Pa).  Per-axis tuples are (x, y, z).

    Every value and its source or reasoning is listed in ``docs/rig_model.md``.
    """

    # --- specimen: masses and static load
    m_hub: float = 24.0            # hub, knuckle, brake, lower strut (moves with wheel centre)
    m_adapter: float = 15.0        # spindle adapter + transducer + link ends (rig side)
    m_piston: tuple = (12.0, 12.0, 18.0)  # piston, rod, swivel, half link, per actuator
    static_load: float = 4200.0    # corner load at the wheel centre [N] (preload, removed)
    # --- vertical suspension
    wheel_rate: float = 55e3       # coil spring + single-wheel anti-roll-bar rate at wheel [N/m]
    bump_gap: float = 0.025        # jounce travel to bump-stop (jounce bumper) contact [m]
    bump_k2: float = 2.6e6         # bump-stop F = k2 d^2 + k4 d^4 [N/m^2] (rate 2 k2 d)
    bump_k4: float = 0.0           # [N/m^4] (final solid block, not reached by road loads)
    rebound_gap: float = 0.080     # rebound travel to rebound-stop contact [m]
    rebound_k2: float = 2.0e7      # [N/m^2]
    rebound_k4: float = 0.0        # [N/m^4]
    damper_ratio: float = 0.95     # damper velocity / wheel vertical velocity (motion ratio)
    damp_comp_low: float = 2000.0  # compression low-speed (bleed) slope [N s/m]
    damp_comp_high: float = 1700.0  # compression high-speed (blow-off) slope [N s/m]
    damp_comp_knee: float = 0.10   # compression knee velocity [m/s]
    damp_reb_low: float = 4000.0   # rebound low-speed slope [N s/m]
    damp_reb_high: float = 2400.0  # rebound high-speed slope [N s/m]
    damp_reb_knee: float = 0.10    # rebound knee velocity [m/s]
    damp_blend: float = 0.03      # velocity over which rebound/compression valves hand over [m/s]
    strut_friction: float = 20.0   # strut Coulomb friction (smoothed) [N]
    friction_vel: float = 0.02     # friction smoothing velocity [m/s]
    top_mount_rate: float = 1.0e6  # damper-rod path of the strut top mount, in series with the
    #                                damper (Maxwell element); 0 = rigid [N/m]
    # --- elastokinematics: wheel centre path x_k(z), y_k(z) = a1 z + a2 z^2
    kin_x1: float = -0.03          # wheel recession per jounce (anti-dive geometry) [-]
    kin_x2: float = -0.6           # [1/m]
    kin_y1: float = 0.025          # wheel-centre track change per jounce (strut inclination) [-]
    kin_y2: float = -1.0           # [1/m]  lower arm arc, -1/(2 L_arm), L_arm ~ 0.36 m
    # --- bushings (compliance about the kinematic path), F = k e (1 + (e/e0)^2) + c de/dt
    bush_kx: float = 8.0e5         # longitudinal wheel-centre stiffness [N/m]
    bush_ex0: float = 0.012        # longitudinal progression length [m]
    bush_cx: float = 3000.0        # [N s/m]
    bush_ky: float = 1.2e6         # lateral wheel-centre stiffness [N/m]
    bush_ey0: float = 0.002        # lateral progression length (bushing snubbing) [m]
    bush_cy: float = 3000.0        # [N s/m]
    # --- rig: links and actuators
    link_length: tuple = (0.50, 0.50, 0.60)  # swivel-to-swivel link lengths [m]
    piston_area: tuple = (1.19e-3, 1.19e-3, 2.0e-3)   # [m^2] (25, 25, 42 kN at 21 MPa)
    stroke: tuple = (0.075, 0.075, 0.125)   # half stroke (+-) [m]
    dead_volume: tuple = (1.0e-4, 1.0e-4, 1.5e-4)  # hoses + manifold + end volumes [m^3]
    bulk_modulus: float = 1.0e9    # effective (oil + hoses + air) [Pa]
    seal_damping: float = 2000.0   # hydrostatic bearing / seal viscous friction [N s/m]
    leakage: tuple = (1e-10, 1e-10, 4e-11)  # cross-port leakage + bypass damping [m^3/s/Pa]
    supply_pressure: float = 21e6  # [Pa]
    valve_rated_flow: tuple = (6.33e-4, 6.33e-4, 2.5e-3)  # at 6.9 MPa valve drop [m^3/s]
    valve_rated_drop: float = 6.9e6  # [Pa] (1000 psi)
    valve_freq: tuple = (110.0, 110.0, 80.0)  # spool natural frequency [Hz]
    valve_damping: float = 0.7
    valve_underlap: float = 0.01   # spool fraction over which the flow-gain sign hands over [-]
    orifice_eps: float = 0.3e6     # pressure regularising sqrt() near zero valve drop [Pa]
    # --- controller (per axis): u = KP e + I + KD d(-meas)/dt (filtered) + KF d(cmd)/dt
    kp: tuple = (8.0e-5, 8.0e-5, 25.0)    # [1/N, 1/N, 1/m] valve fraction per unit error
    ki: tuple = (5.0e-3, 5.0e-3, 50.0)    # [1/(N s), 1/(N s), 1/(m s)]
    kd: tuple = (0.0, 0.0, 0.0)            # [s/N, s/N, s/m]
    kf: tuple = (0.0, 0.0, 0.0)            # command-rate feed-forward
    deriv_filter: float = 0.5e-3   # derivative filter time constant [s]
    # --- measurement
    aa_cutoff: float = 46.0       # response conditioning low-pass (Butterworth) corner [Hz]
    aa_order: int = 8             # its order (poles): band-limits the spindle forces to the
    #                               0-50 Hz data band before sampling at 256 Hz

    def replace(self, **kw: Any) -> "SuspensionParams":
        """A copy with some fields replaced.

        Parameters
        ----------
        **kw
            Field values.

        Returns
        -------
        SuspensionParams
            The copy.
        """
        return dataclasses.replace(self, **kw)


def kernel_values(p: SuspensionParams, dt: float) -> tuple[dict[str, float], dict[str, tuple[float, float, float]]]:
    """The kernel's named parameters (scalars, per-axis vectors) derived from ``p``.

    Parameters
    ----------
    p : SuspensionParams
        The physical parameters.
    dt : float
        The controller period (s).

    Returns
    -------
    scalars : dict
        Kernel scalar name -> value.
    vectors : dict
        Kernel vector name -> (x, y, z).
    """
    vol = [a * 2 * s + d for a, s, d in zip(p.piston_area, p.stroke, p.dead_volume)]
    scalars = dict(MH=p.m_hub, W=p.static_load, KS=p.wheel_rate, GB=p.bump_gap, KB2=p.bump_k2,
                   KB4=p.bump_k4, GR=p.rebound_gap, KR2=p.rebound_k2, KR4=p.rebound_k4, MR=p.damper_ratio,
                   CCL=p.damp_comp_low, CCH=p.damp_comp_high, VKC=p.damp_comp_knee, CRL=p.damp_reb_low,
                   CRH=p.damp_reb_high, VKR=p.damp_reb_knee, VB=p.damp_blend, FF=p.strut_friction,
                   VF=p.friction_vel, KM=p.top_mount_rate, AX1=p.kin_x1, AX2=p.kin_x2, AY1=p.kin_y1,
                   AY2=p.kin_y2, KX=p.bush_kx, EX0=p.bush_ex0, CX=p.bush_cx, KY=p.bush_ky, EY0=p.bush_ey0,
                   CY=p.bush_cy, CA=p.seal_damping, PS=p.supply_pressure,
                   SQDPR=math.sqrt(p.valve_rated_drop), EPSP=p.orifice_eps, SU=p.valve_underlap,
                   ZV=p.valve_damping, AD=math.exp(-dt / p.deriv_filter) if p.deriv_filter > 0 else 0.0,
                   DT=dt)
    vectors = dict(M=[p.m_hub + p.m_adapter + mp for mp in p.m_piston], MP=p.m_piston, L=p.link_length,
                   A=p.piston_area, KH=[4.0 * p.bulk_modulus / V for V in vol], QR=p.valve_rated_flow,
                   WV=[2 * math.pi * f for f in p.valve_freq], KP=p.kp, KI=p.ki, KD=p.kd, KF=p.kf,
                   CL=p.leakage)
    return ({k: float(v) for k, v in scalars.items()},
            {k: tuple(float(x) for x in v) for k, v in vectors.items()})  # type: ignore[misc]


def param_vector(p: SuspensionParams, dt: float, layout: KernelLayout = LAYOUT) -> np.ndarray:
    """The flat parameter vector of the kernel, filled by name from the kernel's layout.

    Parameters
    ----------
    p : SuspensionParams
        The physical parameters.
    dt : float
        The controller period (s).
    layout : KernelLayout
        The kernel's layout (default: parsed from the shipped ``suspension_kernel.c``).

    Returns
    -------
    ndarray
        float64, ``layout.npar`` long.  ValueError when the names Python derives and the names
        the C file defines differ (the two sides would disagree on the layout).
    """
    scalars, vectors = kernel_values(p, dt)
    if set(scalars) != set(layout.scalars) or set(vectors) != set(layout.vectors):
        diff = sorted((set(scalars) | set(vectors)) ^ (set(layout.scalars) | set(layout.vectors)))
        raise ValueError(f"kernel layout and parameter names disagree on {diff}")
    v = np.zeros(layout.npar)
    for name, value in scalars.items():
        v[layout.scalars[name]] = value
    for name, xyz in vectors.items():
        i = layout.vectors[name]
        v[i:i + 3] = xyz
    return v
