"""Rigs drawn at random: suspension corners and full vehicles nobody tuned the ILC for.

The zoo (:mod:`.zoo`) has one documented preset per difficulty; a method tuned on it may only
be good on it. This module draws rigs from documented parameter ranges instead — a random
subset of two to four parameters per rig, each uniform in its range, plus the transducer noise
and the target's level — so that a claim such as "the default needs fewer playouts than the best
fixed classical gain" can be checked on rigs made up after the method was fixed
(``scripts/benchmark_convergence --random N``). The draws depend only on the generator's seed.

==============  ==========================================================================
kind            what is drawn (every other parameter is the rig's default)
==============  ==========================================================================
``corner``      :class:`~.suspension.SuspensionRig` (:data:`CORNER_RANGES`): jounce and
                rebound stop gaps and rates, strut friction, bushing rates and snubbing,
                kinematic coupling, damper ratio, wheel rate, vertical valve flow
``vehicle``     :class:`~.vehicle.FullVehicleRig` (:data:`VEHICLE_RANGES`): body mass and
                inertia, anti-roll bars, the body's isolators
==============  ==========================================================================

Both kinds also draw ``noise`` (transducer noise, % of full scale) and ``target_scale`` (the
target is the rig's default target times it) when they are among the drawn keys.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .base import RigModel
from .zoo import SUSPENSION_NOISE_PCT

__all__ = ["CORNER_RANGES", "VEHICLE_RANGES", "RIG_KINDS", "RandomRig", "draw_rig", "draw_rigs"]

#: SuspensionParams (and ``valve_flow_z``, ``noise``, ``target_scale``) -> (low, high)
CORNER_RANGES: dict[str, tuple[float, float]] = {
    "bump_gap": (0.010, 0.030),          # jounce travel to the bumper [m] (default 0.025)
    "bump_k2": (1.5e6, 6e6),             # bumper progression [N/m^2] (default 2.6e6)
    "rebound_gap": (0.035, 0.080),       # rebound travel to the stop [m] (default 0.080)
    "strut_friction": (10.0, 120.0),     # strut Coulomb friction [N] (default 20)
    "bush_kx": (4e5, 1.2e6),             # longitudinal bushing rate [N/m] (default 8e5)
    "bush_ky": (0.7e6, 2e6),             # lateral bushing rate [N/m] (default 1.2e6)
    "bush_ey0": (0.001, 0.004),          # lateral snubbing length [m] (default 0.002)
    "kin_x1": (-0.06, -0.01),            # wheel recession per jounce (default -0.03)
    "kin_y1": (0.01, 0.05),              # track change per jounce (default 0.025)
    "damper_ratio": (0.8, 1.0),          # damper motion ratio (default 0.95)
    "wheel_rate": (40e3, 75e3),          # coil + anti-roll bar rate at the wheel [N/m] (default 55e3)
    "valve_flow_z": (2.15e-3, 3.0e-3),   # vertical valve rated flow [m^3/s] (default 2.5e-3)
    "noise": (0.005, 0.03),              # transducer noise, % of 25 kN (default 0.01)
    "target_scale": (0.85, 1.05),        # the default target times this
}

#: VehicleParams (and ``noise``, ``target_scale``) -> (low, high)
VEHICLE_RANGES: dict[str, tuple[float, float]] = {
    "sprung_mass": (1100.0, 1600.0),     # [kg] (default 1340)
    "roll_inertia": (400.0, 650.0),      # [kg m^2] (default 500)
    "arb_front": (10e3, 35e3),           # front anti-roll bar at the wheel [N/m] (default 20e3)
    "arb_rear": (4e3, 16e3),             # rear anti-roll bar [N/m] (default 8e3)
    "support_rate": (200e3, 500e3),      # body isolators [N/m each] (default 330e3)
    "support_damping": (3e3, 8e3),       # [N s/m] (default 5e3)
    "noise": (0.005, 0.012),             # transducer noise, % of 25 kN (default 0.01)
    "target_scale": (0.85, 1.05),
}

RIG_KINDS: dict[str, dict[str, tuple[float, float]]] = {"corner": CORNER_RANGES, "vehicle": VEHICLE_RANGES}


@dataclass(frozen=True)
class RandomRig:
    """One drawn rig: ``make(seed=...)`` builds it (a fresh noise seed per call), the
    ``target_scale`` applies to the rig's default target, ``drawn`` holds the drawn values."""

    kind: str
    name: str
    make: Callable[..., RigModel] = field(repr=False, compare=False)
    drawn: dict[str, float] = field(default_factory=dict)
    target_scale: float = 1.0

    def describe(self) -> str:
        """``key=value`` for every drawn parameter, in the order drawn."""
        return " ".join(f"{k}={v:.4g}" for k, v in self.drawn.items())


def _builder(kind: str, params: dict, noise: float) -> Callable[..., RigModel]:
    if kind == "corner":
        from .suspension import SuspensionRig

        def make(seed: int = 0) -> RigModel:
            return SuspensionRig(noise_pct=noise, seed=seed, params=dict(params))
    else:
        from .vehicle import FullVehicleRig

        def make(seed: int = 0) -> RigModel:
            return FullVehicleRig(noise_pct=noise, seed=seed, params=dict(params))
    return make


def draw_rig(kind: str, rng: np.random.Generator, index: int = 0, *, min_keys: int = 2,
             max_keys: int = 4) -> RandomRig:
    """One rig of ``kind`` (``corner`` or ``vehicle``): ``min_keys``..``max_keys`` of its
    ranges' keys, each uniform in its range; ValueError for an unknown kind."""
    ranges = RIG_KINDS.get(kind)
    if ranges is None:
        raise ValueError(f"random rig kind {kind!r} is unknown; choose one of {', '.join(RIG_KINDS)}")
    if not 1 <= min_keys <= max_keys <= len(ranges):
        raise ValueError(f"random rigs: keys per rig {min_keys}..{max_keys} outside 1..{len(ranges)}")
    keys = rng.choice(list(ranges), size=int(rng.integers(min_keys, max_keys + 1)), replace=False)
    drawn = {str(k): float(rng.uniform(*ranges[str(k)])) for k in keys}
    params = dict(drawn)
    scale = params.pop("target_scale", 1.0)
    noise = params.pop("noise", SUSPENSION_NOISE_PCT)   # both rigs' default
    if "valve_flow_z" in params:
        from .params import SuspensionParams
        flow = list(SuspensionParams().valve_rated_flow)
        flow[2] = params.pop("valve_flow_z")
        params["valve_rated_flow"] = tuple(flow)
    return RandomRig(kind=kind, name=f"{kind}{index}", make=_builder(kind, params, float(noise)),
                     drawn=drawn, target_scale=float(scale))


def draw_rigs(kind: str, count: int, seed: int = 0) -> list[RandomRig]:
    """``count`` rigs of ``kind`` from the generator ``numpy.random.default_rng(seed)``: the
    same seed gives the same rigs."""
    rng = np.random.default_rng(seed)
    return [draw_rig(kind, rng, i) for i in range(int(count))]
