"""The ``iterate`` parameters: one table (name, default, type, meaning, check) and its validation.

ROS-free, so the same checks run in the node and in tests: :func:`settings_from_values`
turns a ``{name: value}`` mapping (what the node's parameters hold) into
:class:`IterateSettings` or raises :class:`ParameterError` naming the parameter and the
reason in one line. An integer given for a float parameter is taken as that float; a float
with an integral value is taken for an integer parameter; every number must be finite and in
range. Checks that need the rig (the band against its Nyquist frequency, the noise against
its limits) are made once the rig is known, still before anything is played or written.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable, Optional

from .core.campaign import DEFAULT_PRESET, METHODS, QNILC_PRESETS, CampaignConfig, CampaignError, SignOff
from .core.targetprep import PrepOptions

Check = Callable[[Any], Optional[str]]


class ParameterError(ValueError):
    """A bad parameter value: ``str()`` is ``parameter <name>: <reason>``."""

    def __init__(self, name: str, reason: str) -> None:
        self.name = name
        self.reason = reason
        super().__init__(f"parameter {name}: {reason}")


@dataclass(frozen=True)
class Param:
    """One row of the parameter table."""

    name: str
    default: Any
    description: str
    check: Optional[Check] = None

    @property
    def kind(self) -> type:
        return type(self.default)


def _range(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> Check:
    def check(v: Any) -> Optional[str]:
        ok_lo = v > lo if lo_open else v >= lo
        ok_hi = v < hi if hi_open else v <= hi
        if ok_lo and ok_hi:
            return None
        return (f"must be in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}, "
                f"got {_plain(v)}")
    return check


def _auto_or(inner: Check) -> Check:
    """0 (derived from the band and the rig's sample rate) or a value ``inner`` accepts."""
    def check(v: Any) -> Optional[str]:
        problem = inner(v) if v != 0 else None
        return None if problem is None else f"{problem.split(', got')[0]} or 0 (auto), got {_plain(v)}"
    return check


def _one_of(choices: tuple[str, ...]) -> Check:
    def check(v: Any) -> Optional[str]:
        return None if v in choices else f"must be one of {', '.join(choices)}, got {v!r}"
    return check


def _non_empty(v: Any) -> Optional[str]:
    return None if str(v).strip() else "must not be empty"


def _channel_map(v: Any) -> Optional[str]:
    """'target=rig,...' with no target channel given twice and no rig channel taken twice."""
    rig_of: dict[str, str] = {}
    target_of: dict[str, str] = {}
    for item in filter(None, (s.strip() for s in str(v).split(","))):
        if item.count("=") != 1 or not all(p.strip() for p in item.split("=")):
            return f"expected 'target=rig,...', got {item!r}"
        target, rig = (p.strip() for p in item.split("="))
        if rig_of.get(target, rig) != rig:
            return f"target channel {target!r} is mapped twice, to {rig_of[target]!r} and to {rig!r}"
        if target_of.get(rig, target) != target:
            return f"rig channel {rig!r} is given to two target channels, {target_of[rig]!r} and {target!r}"
        rig_of[target], target_of[rig] = rig, target
    return None


def _each(v: list, lo: float, hi: float) -> Optional[str]:
    bad = [x for x in v if not lo < x <= hi]
    return None if not bad else f"every value must be in ({lo:g}, {hi:g}], got {_plain(bad[0])}"


def _ratio_band(v: list) -> Optional[str]:
    if len(v) == 0:
        return None
    if len(v) != 2:
        return f"expected [lo, hi] or [], got {len(v)} values"
    if not 0 < v[0] <= 1.0 <= v[1]:
        return f"expected 0 < lo <= 1 <= hi, got [{v[0]:g}, {v[1]:g}]"
    return None


#: the parameter table; docs/parameters.md is made from it (scripts/make_parameter_reference)
PARAMETERS: tuple[Param, ...] = (
    Param("target_file", "", "target time history (.rsp/.tim/.drv RPC III or .csv); empty = the embedded default "
          "for the rig's response channels (12 channels for rig full_vehicle)"),
    Param("sample_rate", 0.0, "sample rate of a CSV target without a time column, Hz; 0 = from the file",
          _range(0.0, 1e6)),
    Param("channel_map", "", "target-to-rig channel mapping 'target=rig,...'; empty = match by name", _channel_map),
    Param("method", "qnilc", f"update method: {' or '.join(METHODS)}", _one_of(METHODS)),
    Param("variant", DEFAULT_PRESET, f"QNILC preset: {', '.join(QNILC_PRESETS)}", _one_of(tuple(QNILC_PRESETS))),
    Param("gain", 0.5, "classical learning gain alpha (eq 3)", _range(0.0, 2.0, lo_open=True)),
    Param("max_iterations", 10, "iteration playouts after the initial one", _range(0, 1000)),
    Param("tolerance_pct", 1.0, "stop when every channel's relative RMS error (eq 39) is below this, %",
          _range(0.0, 100.0, lo_open=True)),
    Param("initial_level", 0.1, "initial drive u0 = level * Z r (10 % for specimen safety)",
          _range(0.0, 1.0, lo_open=True)),
    Param("identification_s", 0.0, "length of the white-pink identification noise, s; 0 = 16 H1 segments "
          "(64 s at 0.25 Hz lines)", _auto_or(_range(0.0, 86400.0, lo_open=True))),
    Param("identification_level", 0.1, "identification noise RMS as a fraction of the rig's drive limits",
          _range(0.0, 1.0, lo_open=True)),
    Param("band_low_hz", 0.25, "lower edge of the excitation band; below it Z is held at its quasi-static value, Hz",
          _range(0.0, 1e5)),
    Param("band_high_hz", 50.0, "upper edge of the excitation and correction band, Hz (Z = 0 above)",
          _range(0.0, 1e5, lo_open=True)),
    Param("nfft", 0, "H1 segment length (frequency resolution sample_rate/nfft); 0 = the power of two whose "
          "lines are at most min(band_low_hz, band_high_hz/200) apart (1024 at 256 Hz)", _auto_or(_range(16, 1 << 22))),
    Param("step", 0.1, "QNILC estimating step lambda (eq 22)", _range(0.0, 1.0, lo_open=True)),
    Param("output_dir", "runs", "where run directories <stamp>/ and the link latest go", _non_empty),
    Param("seed", 0, "seed of the identification noise", _range(0, 2**63 - 1)),
    Param("rig_timeout_s", 10.0, "how long to wait for the rig's status at start, s",
          _range(0.0, 86400.0, lo_open=True)),
    Param("response_timeout_s", 60.0, "how long to wait for a response beyond the drive's own duration, s",
          _range(0.0, 86400.0, lo_open=True)),
    Param("save_iteration_drives", False, "also write every iteration's drive into the run directory"),
    Param("report_every_iteration", True, "redraw report.md and its figures after every iteration while the "
          "campaign runs; false = drawn once, when the campaign ends (less CPU beside the rig; a stop by a "
          "signal then waits for that drawing)"),
    Param("rig_namespace", "", "namespace of the rig to use (e.g. /rig_a); empty = the only rig on the graph "
          "(watched for a second one until 5 s after iterate joined the graph, and at least 0.5 s after the "
          "first appears)"),
    Param("rig_name", "", "name of the rig to use when several share a namespace; empty = the only one"),
    Param("resume", "", "continue the campaign of this run directory (or 'latest') where it stopped"),
    Param("continue_on_rig", False, "resume on a rig other than the campaign's (another name, model or kernel): "
          "a new run directory (beside the old one unless output_dir is given), identified again, starting "
          "from the last accepted drive"),
    Param("initial_drive_file", "", "start from this drive (.drv/.rsp RPC III or .csv) instead of u0 = level * Z r"),
    Param("frf_from", "", "reuse the identification of an earlier run directory (or an frf.npz file): "
          "no identification playout"),
    Param("drive_format", "float", "drive files written: 'float' (RPC III FLOATING_POINT) or 'short' "
          "(SHORT_INTEGER scaled to the rig's drive limits)", _one_of(("float", "short"))),
    Param("channel_tolerance_pct", [], "eq 39 tolerance per channel, % (target channel order); empty = "
          "tolerance_pct for every channel", lambda v: _each(v, 0.0, 100.0)),
    Param("damage_ratio_band", [], "sign-off band [lo, hi] of the rainflow pseudo-damage ratio response/target "
          "per channel (slope 5); empty = not a criterion", lambda v: _ratio_band(v)),
    Param("peak_ratio_band", [], "sign-off band [lo, hi] of max|response| / max|target| per channel; empty = "
          "not a criterion", lambda v: _ratio_band(v)),
    Param("target_resample", True, "resample a target at another sample rate to the rig's (scipy.signal."
          "resample_poly, anti-aliasing FIR); false = such a target is refused"),
    Param("target_convert_units", True, "convert the target's units to the rig's response units by name "
          "(N/kN, mm/m, ...; an unknown unit is refused); false = values taken as they are"),
    Param("target_offset", "none", "offset removed from each target channel: none, mean (over the record) or "
          "start (mean of its first second)", _one_of(("none", "mean", "start"))),
    Param("target_highpass_hz", 0.0, "high-pass corner that removes drift below the band (zero-phase "
          "Butterworth), Hz, at most band_low_hz; 0 = none", _range(0.0, 1e5)),
    Param("target_band_filter", False, "band-limit the target to the control band (FFT filter above "
          "band_high_hz); false = a tolerance below a channel's out-of-band floor is refused"),
    Param("drive_set", "", "a drive set: a schedule file (.yaml/.yml/.csv), target files separated by "
          "commas, or 'example' (the shipped set); one identification for every target, a folder per target"),
)
PARAMETER_TABLE: dict[str, Param] = {p.name: p for p in PARAMETERS}

def descriptor(param: Param) -> Any:
    """The ParameterDescriptor the node declares ``param`` with (and ``--help`` prints): its ROS
    type, description, read-only; dynamic typing, so the node's own check converts an integer
    given for a float instead of rclpy refusing it."""
    from rcl_interfaces.msg import ParameterDescriptor
    from rig_contract.rosargs import ros_type
    return ParameterDescriptor(name=param.name, type=ros_type(param.kind), description=param.description,
                               dynamic_typing=True, read_only=True)


def help_rows() -> list[Any]:
    """The ``--help`` table: name, type, default and meaning from each parameter's descriptor."""
    from rig_contract.rosargs import Row, type_name
    rows = []
    for p in PARAMETERS:
        d = descriptor(p)
        rows.append(Row(d.name, type_name(d.type), p.default, d.description))
    return rows


@dataclass(frozen=True)
class IterateSettings:
    """Everything ``iterate`` was asked to do, checked."""

    config: CampaignConfig
    target_file: str
    sample_rate: float
    channel_map: str
    variant: str
    output_dir: str
    rig_timeout_s: float
    response_timeout_s: float
    save_iteration_drives: bool
    rig_namespace: str
    rig_name: str
    resume: str
    continue_on_rig: bool
    initial_drive_file: str
    frf_from: str
    drive_format: str
    values: dict[str, Any]           # the parameter values as given (converted), for the record

    @property
    def live_report(self) -> bool:
        """Whether the report is redrawn after every iteration (``report_every_iteration``)."""
        return bool(self.values["report_every_iteration"])

    def preparation(self) -> PrepOptions:
        """The target preparation the ``target_*`` parameters ask for (:mod:`.core.targetprep`)."""
        v = self.values
        return PrepOptions(resample=v["target_resample"], convert_units=v["target_convert_units"],
                           offset=v["target_offset"], highpass_hz=v["target_highpass_hz"],
                           band_filter=v["target_band_filter"], band_high_hz=self.config.band[1])

    def channel_mapping(self) -> Optional[dict[str, str]]:
        """``channel_map`` as ``{target_name: rig_name}``, or None when empty."""
        items = [s.strip() for s in self.channel_map.split(",") if s.strip()]
        if not items:
            return None
        return {a.strip(): b.strip() for a, b in (item.split("=", 1) for item in items)}


def _plain(v: Any) -> str:
    return repr(float(v)) if isinstance(v, float) else repr(v)


def convert(param: Param, value: Any) -> Any:
    """``value`` as the parameter's type; ParameterError if it cannot be one."""
    kind, name = param.kind, param.name
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ParameterError(name, f"must be true or false, got {value!r}")
    if kind is list:
        return _float_list(name, value)
    if kind is str:
        if isinstance(value, (str, int, float)) and not isinstance(value, bool):
            return str(value)
        raise ParameterError(name, f"must be a string, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(name, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ParameterError(name, f"must be a finite number, got {_plain(value)}")
    if kind is int:
        if isinstance(value, float) and not value.is_integer():
            raise ParameterError(name, f"must be an integer, got {_plain(value)}")
        return int(value)
    return float(value)


def _float_list(name: str, value: Any) -> list[float]:
    """A list of finite numbers (a ROS double or integer array, a list, a tuple) as floats."""
    if isinstance(value, (str, bytes, bool)) or not hasattr(value, "__len__"):
        raise ParameterError(name, f"must be a list of numbers, got {value!r}")
    out = []
    for x in value:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ParameterError(name, f"must be a list of numbers, got {list(value)!r}")
        if not math.isfinite(x):
            raise ParameterError(name, f"must be finite numbers, got {_plain(float(x))}")
        out.append(float(x))
    return out


def settings_from_values(values: dict[str, Any]) -> IterateSettings:
    """Check and convert the parameter values (missing ones take their defaults)."""
    unknown = sorted(set(values) - set(PARAMETER_TABLE))
    if unknown:
        raise ParameterError(unknown[0], "unknown parameter")
    v: dict[str, Any] = {}
    for p in PARAMETERS:
        v[p.name] = convert(p, values.get(p.name, p.default))
        problem = p.check(v[p.name]) if p.check is not None else None
        if problem:
            raise ParameterError(p.name, problem)
    if v["band_high_hz"] <= v["band_low_hz"]:
        raise ParameterError("band_high_hz", f"must be above band_low_hz ({v['band_low_hz']:g}), "
                             f"got {v['band_high_hz']:g}")
    check_combinations(v)
    qnilc = QNILC_PRESETS[v["variant"]]
    try:
        config = CampaignConfig(
            method=v["method"], gain=v["gain"], qnilc=replace(qnilc, schedule=replace(qnilc.schedule, step=v["step"])),
            max_iterations=v["max_iterations"], tolerance_pct=v["tolerance_pct"], initial_level=v["initial_level"],
            band=(v["band_low_hz"], v["band_high_hz"]), identification_s=v["identification_s"],
            identification_level=v["identification_level"], nfft=v["nfft"], seed=v["seed"],
            signoff=SignOff(channel_tolerance_pct=tuple(v["channel_tolerance_pct"]),
                            damage_ratio_band=tuple(v["damage_ratio_band"]) or None,
                            peak_ratio_band=tuple(v["peak_ratio_band"]) or None))
    except CampaignError as exc:   # a combination the table's checks do not see
        raise ParameterError(str(exc).split(":", 1)[0], str(exc).split(":", 1)[-1].strip()) from None
    return IterateSettings(config=config, target_file=v["target_file"], sample_rate=v["sample_rate"],
                           channel_map=v["channel_map"], variant=v["variant"], output_dir=v["output_dir"],
                           rig_timeout_s=v["rig_timeout_s"], response_timeout_s=v["response_timeout_s"],
                           save_iteration_drives=v["save_iteration_drives"], rig_namespace=v["rig_namespace"],
                           rig_name=v["rig_name"], resume=v["resume"],
                           continue_on_rig=v["continue_on_rig"], initial_drive_file=v["initial_drive_file"],
                           frf_from=v["frf_from"], drive_format=v["drive_format"], values=v)


def check_combinations(v: dict[str, Any]) -> None:
    """The checks of the target preparation and drive set parameters against the others."""
    if v["target_highpass_hz"] > v["band_low_hz"]:
        raise ParameterError("target_highpass_hz", f"{v['target_highpass_hz']:g} Hz is above band_low_hz "
                             f"({v['band_low_hz']:g} Hz): a high-pass removes drift below the band, not band content")
    if v["drive_set"].strip():
        for name in ("target_file", "initial_drive_file"):
            if v[name]:
                raise ParameterError(name, f"{v[name]!r} with drive_set {v['drive_set']!r}: a drive set names "
                                     "its targets (and each starts from its own u0)")


def check_for_rig(settings: IterateSettings, sample_rate: float) -> None:
    """The checks that need the rig's sample rate: the band must lie below its Nyquist frequency."""
    nyquist = 0.5 * float(sample_rate)
    band = settings.config.band
    if band[1] >= nyquist:
        raise ParameterError("band_high_hz", f"{band[1]:g} Hz is not below the rig's Nyquist frequency "
                             f"{nyquist:g} Hz (sample rate {float(sample_rate):g} Hz)")
    if (settings.sample_rate and not settings.values["target_resample"]
            and abs(settings.sample_rate - sample_rate) > 1e-6 * sample_rate):
        raise ParameterError("sample_rate", f"{settings.sample_rate:g} Hz, the rig runs at {float(sample_rate):g} Hz")
