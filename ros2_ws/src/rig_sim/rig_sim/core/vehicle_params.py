"""The full-vehicle rig's physical parameters and the flat parameter vector its kernel reads.

:class:`VehicleParams` holds the body (sprung mass, inertias, geometry, restraint, anti-roll
bars) and the front and rear corners (:class:`rig_sim.core.params.SuspensionParams`, the
corner rig's physics with front and rear values; sources and reasoning in
``docs/rig_model.md``, "The full-vehicle rig"); :func:`vehicle_param_vector` lays it out as
``kernel/vehicle_kernel.c`` defines: four corner blocks (FL, FR, RL, RR) of the corner layout,
then the body block (``#define NAME q[i]``), filled by name.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .kernel.layout import VEHICLE_LAYOUT, VehicleLayout
from .params import SuspensionParams, param_vector

__all__ = ["CORNERS", "VehicleParams", "front_corner", "rear_corner", "body_values", "vehicle_param_vector"]

#: the corners in kernel order: front left, front right, rear left, rear right
CORNERS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
#: rated valve flows of the vehicle rig's actuators (x, y, z) at 6.9 MPa [m^3/s]: the corner rig's
#: 38 L/min horizontal valves, 230 L/min vertical ones (the corner's 150 L/min saturates on the
#: sharpest of the four wheels' road events)
VEHICLE_VALVES: tuple[float, float, float] = (6.33e-4, 6.33e-4, 3.83e-3)
#: PID gains with the vertical proportional gain scaled by 150/230: the displacement loop keeps
#: the corner rig's loop gain (valve flow gain x KP) and so its bandwidth
VEHICLE_KP: tuple[float, float, float] = (8.0e-5, 8.0e-5, 25.0 * 150.0 / 230.0)
#: lateral bushing progression length of the vehicle's corners [m] (the corner rig: 2 mm)
VEHICLE_BUSH_EY0 = 0.003


def front_corner() -> SuspensionParams:
    """The front corner on the vehicle: the corner rig's McPherson front, its anti-roll-bar share moved out.

    On the corner rig the body is fixed and the wheel rate (55 N/mm) includes the anti-roll
    bar's single-wheel rate; on the vehicle the bar is a separate left-right element
    (:attr:`VehicleParams.arb_front`), so the corner keeps the spring, top-mount and bushing
    rate: 35 N/mm.  Everything else is the corner rig's default.

    Returns
    -------
    SuspensionParams
        The front corner.
    """
    return SuspensionParams(wheel_rate=35e3, bush_ey0=VEHICLE_BUSH_EY0, valve_rated_flow=VEHICLE_VALVES,
                            kp=VEHICLE_KP)


def rear_corner() -> SuspensionParams:
    """The rear corner: the same strut corner model with rear-axle values (docs/rig_model.md).

    Lighter hub (no steering knuckle, smaller brake), 42 % of the static load, a wheel rate for
    a ride frequency about 10 % above the front's (flat ride), dampers scaled with the critical
    damping sqrt(k m) of the lighter, softer corner (x 0.75), a later jounce bumper, smaller
    recession and track change (a strut/trailing-link rear with little anti-squat).

    Returns
    -------
    SuspensionParams
        The rear corner.
    """
    return SuspensionParams(m_hub=20.0, static_load=3050.0, wheel_rate=29e3, bump_gap=0.035,
                            damp_comp_low=1500.0, damp_comp_high=1275.0, damp_reb_low=3000.0, damp_reb_high=1800.0,
                            kin_x1=-0.02, kin_x2=-0.4, kin_y1=0.015, kin_y2=-0.8, bush_ey0=VEHICLE_BUSH_EY0,
                            valve_rated_flow=VEHICLE_VALVES, kp=VEHICLE_KP)


@dataclass
class VehicleParams:
    """Full-vehicle rig parameters, SI units; the corners are :class:`SuspensionParams`.

    Every value and its source or reasoning is listed in ``docs/rig_model.md``.
    """

    front: SuspensionParams = field(default_factory=front_corner)
    rear: SuspensionParams = field(default_factory=rear_corner)
    sprung_mass: float = 1340.0        # body without the four unsprung corners [kg]
    roll_inertia: float = 500.0        # about the CG's x axis [kg m^2]
    pitch_inertia: float = 2100.0      # about the CG's y axis [kg m^2]
    wheelbase: float = 2.65            # [m]
    track_front: float = 1.55          # [m]
    track_rear: float = 1.53           # [m]
    cg_height: float = 0.55            # above the ground [m]
    wheel_centre_height: float = 0.31  # above the ground: the corner points on the body [m]
    restraint_height: float = 0.86     # x / y / yaw restraint above the ground [m]
    arb_front: float = 20e3            # front anti-roll bar, rate at the wheel (one wheel moved) [N/m]
    arb_rear: float = 8e3              # rear anti-roll bar [N/m]
    support_rate: float = 330e3        # body held at four jacking points on elastomer isolators [N/m each]
    support_damping: float = 5.0e3     # viscous damping of each isolator [N s/m]
    support_x: float = 0.9             # isolators at x = +-support_x from the CG [m]
    support_y: float = 0.65            # and y = +-support_y (the sills) [m]

    def replace(self, **kw: Any) -> "VehicleParams":
        """A copy with some fields replaced.

        Parameters
        ----------
        **kw
            Field values (``front`` / ``rear`` may be a dict of corner overrides).

        Returns
        -------
        VehicleParams
            The copy.
        """
        for axle in ("front", "rear"):
            if isinstance(kw.get(axle), dict):
                kw[axle] = getattr(self, axle).replace(**kw[axle])
        return dataclasses.replace(self, **kw)

    def corner(self, name: str) -> SuspensionParams:
        """The parameters of corner ``name`` (``FL``, ``FR``: front; ``RL``, ``RR``: rear).

        Parameters
        ----------
        name : str
            A name of :data:`CORNERS`.

        Returns
        -------
        SuspensionParams
            That axle's corner.
        """
        return self.front if name.startswith("F") else self.rear

    @property
    def cg_behind_front_axle(self) -> float:
        """The CG's distance behind the front axle [m], from the static corner loads."""
        wf, wr = self.front.static_load, self.rear.static_load
        return self.wheelbase * wr / (wf + wr)


def body_values(v: VehicleParams) -> dict[str, float]:
    """The kernel's body parameters derived from ``v``.

    The restraint holds the body in x, y and yaw at ``restraint_height``, so the body rotates
    in roll and pitch about the restraint's axes: the inertias are taken about them (parallel
    axes, + m z_r^2) and the corner points' horizontal motion is (z_a - z_r) times the angle.

    Parameters
    ----------
    v : VehicleParams
        The vehicle.

    Returns
    -------
    dict
        Body parameter name (``vehicle_kernel.c``) -> value.
    """
    a = v.cg_behind_front_axle
    zr = v.restraint_height - v.cg_height
    return {"BM": v.sprung_mass, "BIXX": v.roll_inertia + v.sprung_mass * zr ** 2,
            "BIYY": v.pitch_inertia + v.sprung_mass * zr ** 2, "XF": a, "XR": v.wheelbase - a,
            "TF": v.track_front, "TR": v.track_rear, "ZA": v.wheel_centre_height - v.cg_height, "ZRS": zr,
            "KAF": v.arb_front, "KAR": v.arb_rear, **support_values(v)}


def support_values(v: VehicleParams) -> dict[str, float]:
    """The body support's heave, roll and pitch rates and dampings (kernel names).

    Four isolators at (+-support_x, +-support_y), symmetric about the CG, so heave, roll and
    pitch do not couple through them: heave 4 k, roll 4 k y^2, pitch 4 k x^2 (damping alike).

    Parameters
    ----------
    v : VehicleParams
        The vehicle.

    Returns
    -------
    dict
        ``KBZ``, ``KBX``, ``KBY``, ``CBZ``, ``CBX``, ``CBY``.
    """
    k, c, x2, y2 = v.support_rate, v.support_damping, v.support_x ** 2, v.support_y ** 2
    return {"KBZ": 4 * k, "KBX": 4 * k * y2, "KBY": 4 * k * x2, "CBZ": 4 * c, "CBX": 4 * c * y2, "CBY": 4 * c * x2}


def vehicle_param_vector(v: VehicleParams, dt: float, layout: VehicleLayout = VEHICLE_LAYOUT) -> np.ndarray:
    """The flat parameter vector of the full-vehicle kernel, filled by name.

    Parameters
    ----------
    v : VehicleParams
        The vehicle.
    dt : float
        The controller period (s).
    layout : VehicleLayout
        The kernel's layout (default: parsed from the shipped ``vehicle_kernel.c``).

    Returns
    -------
    ndarray
        float64, ``layout.npar`` long: FL, FR (front), RL, RR (rear) corner blocks, then the
        body.  ValueError when the body names Python derives and the C file's differ.
    """
    body = body_values(v)
    if set(body) != set(layout.body):
        raise ValueError(f"vehicle kernel layout and body parameter names disagree on {sorted(set(body) ^ set(layout.body))}")
    blocks = [param_vector(v.corner(name), dt, layout.corner) for name in CORNERS[:layout.ncorner]]
    q = np.zeros(layout.nbody)
    for name, value in body.items():
        q[layout.body[name]] = float(value)
    return np.concatenate(blocks + [q])
