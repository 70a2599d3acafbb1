"""The one registry of rig models: a name (the node's ``rig`` parameter) -> a model.

``suspension`` (the physically based default, alias ``mcpherson`` and ``corner``), ``linear``
(a benign linear plant: 3x3 by default, ``channels=N`` for N channels), ``published`` (the
paper's eqs 30-38, stabilised), ``full_vehicle`` (four suspension corners coupled through the
vehicle body, 12 channels; alias ``vehicle``) and the zoo of rigs nobody tuned the method for
(:mod:`.zoo`: ``bump-stop``, ``valve-flow``, ``noisy``, ``strut-friction``, ``resonance``,
``reference``).
"""
from __future__ import annotations

from typing import Any, Callable, Optional

from .base import RigModel
from .published import benign_linear_rig, published_rig
from .scaled_linear import MultiChannelLinearRig
from .suspension import SuspensionRig
from .zoo import ZOO
from .vehicle import FullVehicleRig

__all__ = ["RIG_NAMES", "DEFAULT_RIG", "RIG_ALIASES", "make_rig", "canonical_rig_name", "linear_rig"]


def linear_rig(*, channels: int = 3, sample_rate: float = 256.0, noise_pct: float = 0.02,
               seed: Optional[int] = 0) -> RigModel:
    """The ``linear`` rig: the benign 3x3 plant, or an N-channel one for scale runs.

    Parameters
    ----------
    channels : int
        3 (default): :func:`rig_sim.core.published.benign_linear_rig`; any other N >= 1:
        :class:`rig_sim.core.scaled_linear.MultiChannelLinearRig`.
    sample_rate : float
        Hz.
    noise_pct : float
        Transducer noise RMS, % of 5 kN.
    seed : int
        Seed of the noise.

    Returns
    -------
    RigModel
        The plant; ValueError for a channel count below 1.
    """
    if channels == 3 and not isinstance(channels, bool):
        return benign_linear_rig(sample_rate=sample_rate, noise_pct=noise_pct, seed=0 if seed is None else seed)
    return MultiChannelLinearRig(channels=channels, sample_rate=sample_rate, noise_pct=noise_pct, seed=seed)


_FACTORIES: dict[str, Callable[..., RigModel]] = {
    "suspension": SuspensionRig,
    "linear": linear_rig,
    "published": published_rig,
    "full_vehicle": FullVehicleRig,
}
_FACTORIES.update({n: f for n, f in ZOO.items() if f is not None and n not in ("corner", "linear", "full-vehicle")})

#: the rig names, the default first
RIG_NAMES: tuple[str, ...] = tuple(_FACTORIES)
#: the default rig
DEFAULT_RIG: str = RIG_NAMES[0]
#: other accepted spellings -> the rig's name
RIG_ALIASES: dict[str, str] = {"mcpherson": "suspension", "corner": "suspension", "default": DEFAULT_RIG,
                               "vehicle": "full_vehicle", "full-vehicle": "full_vehicle"}


def canonical_rig_name(name: str) -> str:
    """The registry name of a rig name or alias (case and surrounding blanks ignored).

    Parameters
    ----------
    name : str
        A name of :data:`RIG_NAMES` or :data:`RIG_ALIASES`.

    Returns
    -------
    str
        The name in :data:`RIG_NAMES`; ValueError (one line) for an unknown name.
    """
    key = str(name).strip().lower()
    key = RIG_ALIASES.get(key, key)
    if key not in _FACTORIES:
        raise ValueError(f"unknown rig {name!r}; choose one of {', '.join(RIG_NAMES)}")
    return key


def make_rig(name: str = DEFAULT_RIG, **kwargs: Any) -> RigModel:
    """Build a rig model by name.

    Parameters
    ----------
    name : str
        A name of :data:`RIG_NAMES` (or an alias).
    **kwargs
        Model keyword arguments (``noise_pct``, ``seed``, ...).

    Returns
    -------
    RigModel
        The model; ValueError for an unknown name.
    """
    return _FACTORIES[canonical_rig_name(name)](**kwargs)
