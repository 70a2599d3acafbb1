"""The one registry of rig models: a name (the node's ``rig`` parameter) -> a model.

``suspension`` (the physically based default, alias ``mcpherson`` and ``corner``), ``linear``
(a benign linear 3x3 plant), ``published`` (the paper's eqs 30-38, stabilised), and the zoo of
rigs nobody tuned the method for (:mod:`.zoo`: ``bump-stop``, ``valve-flow``, ``noisy``,
``strut-friction``, ``resonance``, ``reference``).
"""
from __future__ import annotations

from typing import Any, Callable

from .base import RigModel
from .published import benign_linear_rig, published_rig
from .suspension import SuspensionRig
from .zoo import ZOO

__all__ = ["RIG_NAMES", "DEFAULT_RIG", "RIG_ALIASES", "make_rig", "canonical_rig_name"]

_FACTORIES: dict[str, Callable[..., RigModel]] = {
    "suspension": SuspensionRig,
    "linear": benign_linear_rig,
    "published": published_rig,
}
_FACTORIES.update({n: f for n, f in ZOO.items() if f is not None and n not in ("corner", "linear")})

#: the rig names, the default first
RIG_NAMES: tuple[str, ...] = tuple(_FACTORIES)
#: the default rig
DEFAULT_RIG: str = RIG_NAMES[0]
#: other accepted spellings -> the rig's name
RIG_ALIASES: dict[str, str] = {"mcpherson": "suspension", "corner": "suspension", "default": DEFAULT_RIG}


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
