"""The rig_sim node's parameters: declared up front with descriptors, read and checked once.

Every parameter is declared with a :class:`ParameterDescriptor` (description, read-only
except ``real_time_factor``) and ``dynamic_typing``, so the node checks the types itself: an
integer given for a float (``-p noise_pct:=1``) is taken as that float, a float given for an
integer (``-p seed:=1.5``) or text for a number is a :class:`ParameterError`, which ``main``
turns into one line ``rig_sim: error: parameter <name>: <reason>`` and exit status 2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rig_contract.rosargs import Row, ros_type, type_name, unknown_overrides

from .core.base import RigModel
from .core.registry import DEFAULT_RIG, RIG_NAMES, canonical_rig_name
from .core.scaled_linear import MAX_CHANNELS
#: the highest sample rate ``sample_rate`` accepts, Hz
MAX_SAMPLE_RATE = 8192.0

__all__ = ["ParameterError", "ParamSpec", "PARAMETERS", "NodeSettings", "declare_settings", "apply_limits",
           "descriptor", "help_rows",
           "coerce", "rig_kwargs", "check_channels", "default_rig_name", "optional_float"]


class ParameterError(ValueError):
    """A bad node parameter: ``str()`` is ``parameter <name>: <reason>``."""

    def __init__(self, name: str, reason: str) -> None:
        self.name, self.reason = name, reason
        super().__init__(f"parameter {name}: {reason}")


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter: name, default, kind (float, int, str, float_list), description."""

    name: str
    default: Any
    kind: str
    description: str
    read_only: bool = True


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("rig", DEFAULT_RIG, "str", f"rig model: {', '.join(RIG_NAMES)}"),
    ParamSpec("rig_name", "", "str", "the name drives must be addressed to (TimeHistory.rig_name); empty = "
                                     "the node's namespace without the leading slash, else the model's name"),
    ParamSpec("real_time_factor", 0.0, "float", "0 = as fast as possible; r > 0 = play and stream the "
                                                "response at r x real time", read_only=False),
    ParamSpec("noise_pct", -1.0, "float", "transducer noise RMS, % of the model's full scale; < 0 = the "
                                          "model's default"),
    ParamSpec("seed", 0, "int", "seed of the measurement noise"),
    ParamSpec("channels", 3, "int", f"drive/response channel pairs of rig linear (1-{MAX_CHANNELS}; 3 = the "
                                    "benign 3x3 plant); the other rigs have fixed channels"),
    ParamSpec("sample_rate", 0.0, "float", "sample rate of rig linear, Hz (0 = 256; > 0 up to 8192); the other "
                                           "rigs have their own"),
    ParamSpec("block_size", 128, "int", "samples simulated and streamed per ForceBlock (>= 1)"),
    ParamSpec("status_period_s", 1.0, "float", "period of rig/status and /diagnostics, s (> 0)"),
    ParamSpec("abort_ramp_s", 0.25, "float", "after rig/abort the drive ramps to zero over this, s (>= 0)"),
    ParamSpec("drive_limits", [0.0], "float_list", "per drive channel |u| limit (interlock); [0.0] = the "
                                                   "model's"),
    ParamSpec("response_limits", [0.0], "float_list", "per response channel |y| limit (interlock); [0.0] = "
                                                      "the model's"),
)


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ParameterDescriptor the node declares ``spec`` with (and ``--help`` prints).

    Parameters
    ----------
    spec : ParamSpec
        The parameter.

    Returns
    -------
    ParameterDescriptor
        Its ROS type, description and read-only flag; dynamic typing, so the node's own check
        (:func:`coerce`) converts an integer given for a float instead of rclpy refusing it.
    """
    return ParameterDescriptor(name=spec.name, type=ros_type(spec.kind), description=spec.description,
                               read_only=spec.read_only, dynamic_typing=True)


def help_rows() -> list[Row]:
    """The ``rig_sim --help`` table, from the descriptors the node declares.

    Returns
    -------
    list of Row
        Name, type, default and meaning of every parameter.
    """
    return [Row(d.name, type_name(d.type), spec.default, d.description + ("" if spec.read_only else
                                                                          " (may be set while running)"))
            for spec, d in ((spec, descriptor(spec)) for spec in PARAMETERS)]


def coerce(spec: ParamSpec, value: Any) -> Any:
    """A parameter value as its spec's kind (an int for a float is that float).

    Parameters
    ----------
    spec : ParamSpec
        The parameter.
    value : Any
        The value as declared (any ROS parameter type).

    Returns
    -------
    Any
        float, int, str or list of float; ParameterError when the value is of another type.
    """
    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if spec.kind == "float" and number(value):
        out = float(value)
        if not math.isfinite(out):
            raise ParameterError(spec.name, f"must be finite, got {value!r}")
        return out
    if spec.kind == "int" and isinstance(value, int) and not isinstance(value, bool):
        return int(value)
    if spec.kind == "str" and isinstance(value, str):
        return value
    if spec.kind == "float_list" and isinstance(value, (list, tuple)) and value and all(number(v) for v in value):
        return [float(v) for v in value]
    what = {"float": "a number", "int": "an integer", "str": "a string",
            "float_list": "a list of numbers, e.g. [1.0, 2.0, 3.0]"}[spec.kind]
    raise ParameterError(spec.name, f"must be {what}, got {value!r}")


@dataclass
class NodeSettings:
    """The node's parameters, read and checked."""

    rig: str
    rig_name: str
    real_time_factor: float
    noise_pct: float
    seed: int
    channels: int
    sample_rate: float
    block_size: int
    status_period_s: float
    abort_ramp_s: float
    drive_limits: list[float]
    response_limits: list[float]


def declare_settings(node: Node) -> NodeSettings:
    """Declare every parameter of :data:`PARAMETERS` on ``node`` and read them.

    Parameters
    ----------
    node : Node
        The node (its overrides come from the command line and ``parameter_overrides``).

    Returns
    -------
    NodeSettings
        The values (``rig_name`` as given: empty means the default, resolved by the node).
        ParameterError on a wrong type or value.
    """
    values: dict[str, Any] = {}
    for spec in PARAMETERS:
        node.declare_parameter(spec.name, spec.default, descriptor(spec))
    unknown = unknown_overrides(node, [spec.name for spec in PARAMETERS])
    if unknown:
        name, near = unknown[0]
        raise ParameterError(name, "unknown parameter of rig_sim" + (f" (did you mean {near}?)" if near else "")
                             + "; 'rig_sim --help' lists them")
    for spec in PARAMETERS:
        values[spec.name] = coerce(spec, node.get_parameter(spec.name).value)
    s = NodeSettings(**values)
    if s.real_time_factor < 0:
        raise ParameterError("real_time_factor", "must be >= 0 (0 = as fast as possible)")
    if s.block_size < 1:
        raise ParameterError("block_size", f"must be >= 1, got {s.block_size}")
    if not s.status_period_s > 0:
        raise ParameterError("status_period_s", f"must be > 0, got {s.status_period_s:g}")
    if s.abort_ramp_s < 0:
        raise ParameterError("abort_ramp_s", f"must be >= 0, got {s.abort_ramp_s:g}")
    if not 1 <= s.channels <= MAX_CHANNELS:
        raise ParameterError("channels", f"must be 1..{MAX_CHANNELS}, got {s.channels}")
    if not (s.sample_rate == 0 or 1.0 <= s.sample_rate <= MAX_SAMPLE_RATE):
        raise ParameterError("sample_rate", f"must be 0 (the rig's own) or 1..{MAX_SAMPLE_RATE:g} Hz, "
                                            f"got {s.sample_rate:g}")
    if s.rig_name != s.rig_name.strip():
        raise ParameterError("rig_name", f"has leading or trailing blanks: {s.rig_name!r}")
    return s


def apply_limits(model: RigModel, settings: NodeSettings) -> None:
    """Set the model's interlock limits from ``drive_limits`` / ``response_limits`` ([0.0] = keep).

    Parameters
    ----------
    model : RigModel
        The model (its channel specs are changed in place).
    settings : NodeSettings
        The node's parameters.
    """
    for name, specs, limits in (("drive_limits", model.drives, settings.drive_limits),
                                ("response_limits", model.responses, settings.response_limits)):
        if limits == [0.0]:
            continue
        if len(limits) != len(specs) or not all(v > 0 for v in limits):
            raise ParameterError(name, f"needs {len(specs)} positive values "
                                       f"({', '.join(c.name for c in specs)}), got {limits}")
        for spec, limit in zip(specs, limits):
            spec.limit = limit


def rig_kwargs(settings: NodeSettings) -> dict[str, Any]:
    """The model keyword arguments the parameters give (seed; noise_pct when >= 0; channels for ``linear``).

    Parameters
    ----------
    settings : NodeSettings
        The node's parameters.

    Returns
    -------
    dict
        For :func:`rig_sim.core.registry.make_rig`.
    """
    kwargs: dict[str, Any] = {"seed": settings.seed}
    if settings.noise_pct >= 0:
        kwargs["noise_pct"] = settings.noise_pct
    try:
        linear = canonical_rig_name(settings.rig) == "linear"
    except ValueError:      # an unknown rig: make_rig says so
        linear = False
    if linear:
        kwargs["channels"] = settings.channels
        if settings.sample_rate > 0:
            kwargs["sample_rate"] = settings.sample_rate
    return kwargs


def check_channels(model: RigModel, settings: NodeSettings) -> None:
    """ParameterError when ``channels`` is set for a rig whose channels are fixed.

    Parameters
    ----------
    model : RigModel
        The model made from the parameters.
    settings : NodeSettings
        The node's parameters (``channels`` = 3, the default, or the model's own count is accepted).
    """
    n = len(model.drives)
    if settings.sample_rate > 0 and abs(settings.sample_rate - float(model.sample_rate)) > 1e-9:
        raise ParameterError("sample_rate", f"{settings.sample_rate:g} Hz given, but rig {model.name!r} runs at "
                                            f"{float(model.sample_rate):g} Hz (sample_rate applies to rig linear)")
    if settings.channels not in (3, n):
        raise ParameterError("channels", f"{settings.channels} given, but rig {model.name!r} has {n} fixed "
                                         "channels (channels applies to rig linear)")


def default_rig_name(namespace: str, model_name: str, given: str = "") -> str:
    """The rig's addressing name.

    Parameters
    ----------
    namespace : str
        The node's namespace ("/" for none).
    model_name : str
        The model's name.
    given : str
        The ``rig_name`` parameter ("" = default).

    Returns
    -------
    str
        ``given``, else the namespace without the leading slash, else the model's name.
    """
    if given:
        return given
    ns = namespace.strip("/")
    return ns or model_name


def optional_float(value: Any) -> Optional[float]:
    """A numeric parameter value as float.

    Parameters
    ----------
    value : Any
        A parameter value.

    Returns
    -------
    float or None
        The value (an int accepted), None when it is not a finite number.
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(float(value)):
        return float(value)
    return None
