"""The rig zoo: emulated rigs that are hard in one documented way each, with a target that
drives every rig into its nonlinearity.

Every preset is built from the public rig classes (:class:`~.suspension.SuspensionRig` with
:class:`~.suspension.SuspensionParams` overrides, :class:`~.published.LinearRig`); nothing
here changes the simulation kernel. ``ZOO[name](seed=..., noise_pct=...)`` builds a rig
(``noise_pct`` negative or None = the preset's own transducer noise), ``zoo_target(name, default)``
returns the preset's target (samples x 3, N) and ``ZOO_DOC[name]`` says what makes the rig
hard and what the target is. The measured figures (FRF level dependence, the classical gain
sweep) are in docs/benchmarks.md ("The rig zoo"), made by ``scripts/benchmark_convergence --zoo``.

==================  ==========================================================================
preset              what makes it hard
==================  ==========================================================================
``corner``          the default corner: lower-arm bushings snub after 1-2 mm (lateral rate 2.8x
                    at the road peaks), progressive jounce bumper; classical alpha = 1 diverges
                    laterally
``linear``          nothing: the benign linear 3x3 plant (the reference every method passes)
``bump-stop``       an early, stiff jounce bumper (contact after 12 mm instead of 25 mm, 1.5x
                    the progression): the vertical channel hardens at target level
``valve-flow``      the vertical servo-valve rated at 84 % of the default flow: it saturates on
                    the target's fast jounce, a rate limit that leaves a floor just below 1 %
``noisy``           transducer noise 7 N RMS (0.75 % of the lowest channel's RMS): the 1 %
                    tolerance sits just above the noise floor, estimated gains are biased
``strut-friction``  5x the strut Coulomb friction with a 4x sharper stick-slip transition: a
                    dead band that makes the 10 % identification see a stiffer, more damped
                    vertical channel than the target level does (-40 % |G33| at 5 Hz)
``resonance``       a linear rig whose vertical path has a lightly damped (zeta = 0.01) 11 Hz
                    mode, inside the target's band: H1 with 0.25 Hz lines misses its peak
``reference``       the kind of rig a user measured: hardening bump stop, load-dependent
                    longitudinal gain (a small longitudinal piston near its pressure capacity),
                    weak cross-coupling, low noise
``full-vehicle``    the 12-channel full vehicle (:class:`~.vehicle.FullVehicleRig`): four snubbing,
                    bump-stopped corners coupled through the body; its own 12-channel target
==================  ==========================================================================
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from .base import RigModel
from .published import LinearRig, second_order, _three_axis_rig, benign_linear_rig
from .suspension import SuspensionRig

RigFactory = Callable[..., RigModel]

#: the default noise of a SuspensionRig, % of its 25 kN transducer full scale
SUSPENSION_NOISE_PCT = 0.01


def _noise(noise_pct: Optional[float], default: float) -> float:
    return default if noise_pct is None or noise_pct < 0 else float(noise_pct)


def _suspension(name: str, params: dict, default_noise: float = SUSPENSION_NOISE_PCT) -> RigFactory:
    def make(*, seed: int = 0, noise_pct: Optional[float] = None) -> RigModel:
        rig = SuspensionRig(noise_pct=_noise(noise_pct, default_noise), seed=seed, params=dict(params))
        rig.name = name
        return rig
    make.__name__ = f"make_{name.replace('-', '_')}"
    return make


def linear_rig(*, seed: int = 0, noise_pct: Optional[float] = None) -> RigModel:
    """The benign linear rig (``noise_pct`` in % of 5 kN; default 0.02 %)."""
    return benign_linear_rig(noise_pct=_noise(noise_pct, 0.02), seed=seed)


def resonance_rig(*, seed: int = 0, noise_pct: Optional[float] = None, zeta: float = 0.01,
                  f_mode: float = 11.0) -> LinearRig:
    """The benign linear rig with a lightly damped vertical mode (Z -> Fz and Z -> Fx) at ``f_mode``.

    The half-power bandwidth 2 zeta f is 0.22 Hz, below the H1 line spacing of 0.25 Hz (nfft
    1024 at 256 Hz): the identified peak is low and mis-placed, so the impedance is wrong by a
    large factor on the few lines around the mode, and the mode rings for 1/(zeta w) = 1.4 s,
    longer than the 1 s lead-in.
    """
    fs = 256.0
    tf = {
        (0, 0): second_order(1.0, 25.0, 0.6, fs),
        (1, 1): second_order(1.0, 22.0, 0.55, fs),
        (2, 2): second_order(60.0, f_mode, zeta, fs),
        (0, 1): second_order(0.08, 18.0, 0.4, fs),
        (1, 0): second_order(0.10, 20.0, 0.4, fs),
        (0, 2): second_order(3.0, f_mode, zeta, fs),
        (1, 2): second_order(2.0, 14.0, 0.3, fs),
        (2, 0): second_order(0.15, 16.0, 0.4, fs),
        (2, 1): second_order(0.05, 19.0, 0.4, fs),
    }
    return _three_axis_rig("resonance", tf, (2.0e4, 2.0e4, 200.0), (4.0e4, 4.0e4, 6.0e4), fs,
                           _noise(noise_pct, 0.02), seed)


#: SuspensionParams overrides of the suspension-based presets
ZOO_PARAMS: dict[str, dict] = {
    "corner": {},
    "bump-stop": {"bump_gap": 0.012, "bump_k2": 4.0e6},
    "valve-flow": {"valve_rated_flow": (6.33e-4, 6.33e-4, 2.1e-3)},
    "noisy": {},
    "strut-friction": {"strut_friction": 100.0, "friction_vel": 0.005},
    "reference": {"bump_gap": 0.012, "bump_k2": 4.0e6, "piston_area": (0.4e-3, 1.19e-3, 2.0e-3),
                  "kin_x1": -0.015, "kin_y1": 0.012},
}

def _full_vehicle(*, seed: Optional[int] = 0, noise_pct: Optional[float] = None) -> RigModel:
    """The 12-channel full vehicle (:class:`rig_sim.core.vehicle.FullVehicleRig`) with its noise."""
    from .vehicle import FullVehicleRig
    return FullVehicleRig(seed=seed, **({} if noise_pct is None or noise_pct < 0 else {"noise_pct": noise_pct}))


ZOO: dict[str, Optional[RigFactory]] = {
    "corner": _suspension("corner", ZOO_PARAMS["corner"]),
    "linear": linear_rig,
    "bump-stop": _suspension("bump-stop", ZOO_PARAMS["bump-stop"]),
    "valve-flow": _suspension("valve-flow", ZOO_PARAMS["valve-flow"]),
    "noisy": _suspension("noisy", ZOO_PARAMS["noisy"], default_noise=0.028),
    "strut-friction": _suspension("strut-friction", ZOO_PARAMS["strut-friction"]),
    "resonance": resonance_rig,
    "reference": _suspension("reference", ZOO_PARAMS["reference"], default_noise=0.005),
    "full-vehicle": _full_vehicle,
}

#: the target of each preset as a scale of the default target (1.0: the default target as is)
ZOO_TARGET_SCALE: dict[str, float] = {name: 1.0 for name in ZOO}

ZOO_DOC: dict[str, str] = {
    "corner": "the default rig (suspension): bushing snubbing laterally, progressive bumper vertically; "
              "target: the default target",
    "linear": "the benign linear 3x3 plant; target: the default target",
    "bump-stop": "jounce bumper contact at 12 mm (default 25 mm), k2 4e6 N/m^2 (default 2.6e6): the "
                 "braking and cornering jounce of the default target sits on it; target: the default target",
    "valve-flow": "vertical valve rated 2.1e-3 m^3/s (default 2.5e-3): the spool saturates on the target's "
                  "fast jounce; at 2.0e-3 the target is out of reach (Fz floor 1.4 %), at 2.2e-3 the "
                  "saturation is no longer active; target: the default target",
    "noisy": "transducer noise 0.028 % of 25 kN = 7 N RMS, 0.75 % of the lowest target channel's RMS; "
             "target: the default target",
    "strut-friction": "strut Coulomb friction 100 N (default 20 N) with a 0.005 m/s transition (default "
                      "0.02 m/s); target: the default target",
    "resonance": "linear rig, vertical mode at 11 Hz with zeta 0.01; target: the default target (85 % of "
                 "its vertical power below 15 Hz)",
    "reference": "bump stop as bump-stop, longitudinal piston 0.4e-3 m^2 (default 1.19e-3: 7.8 MPa at the "
                 "target's 3.1 kN peak, so the valve's flow gain sqrt(Ps - PL) drops with load), elastokinematic "
                 "coupling halved, noise 0.005 % of 25 kN; target: the default target",
    "full-vehicle": "the 12-channel full vehicle (rig full_vehicle): four corners coupled through the body on "
                    "isolators, 12 drives and 12 spindle forces; target: its own 12-channel target",
}

ZOO_NAMES: tuple[str, ...] = tuple(n for n, f in ZOO.items() if f is not None)


def make_zoo_rig(name: str, *, seed: int = 0, noise_pct: Optional[float] = None) -> RigModel:
    """Build the zoo preset ``name``; ValueError (one line) for an unknown or reserved name."""
    factory = ZOO.get(name)
    if factory is None:
        why = "is reserved (not built yet)" if name in ZOO else "is unknown"
        raise ValueError(f"zoo rig {name!r} {why}; choose one of {', '.join(ZOO_NAMES)}")
    return factory(seed=seed, noise_pct=noise_pct)


def zoo_target(name: str, default_target: np.ndarray) -> np.ndarray:
    """The target of preset ``name`` (samples x channels, N), made from the suite's default target.

    ``default_target`` is the shipped target for the rig's channels,
    ``ilc_drivefile.core.targets.default_target_for(rig.response_channels).data`` (21 s at
    256 Hz; the 12-channel one for the full vehicle; passed in so that rig_sim does not depend
    on the ILC package); every preset's target is it times :data:`ZOO_TARGET_SCALE` (1.0 for
    all of today's presets).
    """
    if name not in ZOO_TARGET_SCALE or ZOO.get(name) is None:
        raise ValueError(f"zoo rig {name!r} has no target; choose one of {', '.join(ZOO_NAMES)}")
    return ZOO_TARGET_SCALE[name] * np.asarray(default_target, dtype=np.float64)
