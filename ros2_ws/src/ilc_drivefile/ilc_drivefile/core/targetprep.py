"""Target preparation: what a road-load record needs before it is a campaign's target.

A lab's target comes from road load data acquisition (wheel force transducers at 409.6, 512,
1024 or 2048 Hz, in kN or N, with offsets and slow drift, with content above the rig's control
band). Each step here is a pure function on arrays; :func:`prepare_target` runs the steps a
:class:`PrepOptions` asks for, in this order, and says what each did:

1. ``units``: every channel converted to the rig's response unit by name (:func:`unit_factor`;
   N/kN/daN/MN/lbf, m/mm/cm/um/in, N.m/kN.m, m/s^2/g, rad/deg, ...); an unknown unit, or a
   quantity that is not the rig's (mm for N), is refused. A channel whose unit is not stated is
   taken to be in the rig's unit, and the report says so.
2. ``resample``: to the rig's sample rate with :func:`scipy.signal.resample_poly` (a
   polyphase FIR anti-aliasing filter: Kaiser window, beta 5, cut off at the lower of the two
   Nyquist frequencies) at the ratio up/down of the two rates (:func:`rate_ratio`: exact when
   the rates' ratio is a fraction with terms up to :data:`MAX_FACTOR`, otherwise the nearest
   such fraction, whose rate error is stated).
3. ``offset``: ``mean`` removes each channel's mean over the record, ``start`` its mean over
   the first second (a transducer zeroed on a quiet start).
4. ``highpass``: drift below the band removed by a 2nd-order Butterworth high-pass run forward
   and backward (zero phase; -6 dB at the corner).
5. ``band_filter``: the target band-limited to the control band (:func:`band_limit`, an FFT
   filter: every line above ``band_high_hz`` set to zero).

The **out-of-band floor** (:func:`out_of_band_pct`) is the part of a channel's RMS above
``band_high_hz``, in percent of its RMS, on the record as the campaign plays it (lead-in and
lead-out of zeros around the target): eq 39 counts the whole target, but the campaign's drive
has no content above the band (the impedance is zero there), so the response has none but what
the rig's nonlinearity makes, and the error there stays the target's own content there. It is
the relative RMS error a drive reaches when everything in the band is matched. Below
``band_low_hz`` the impedance is held at its quasi-static value, not zero: the campaign does
correct there (slow manoeuvre loads), so that content is no part of the floor (docs/driveset.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Sequence

import numpy as np

from .records import InputError, TimeHistory

#: the largest up or down factor of a resampling ratio (the polyphase filter has about 20 x this many taps)
MAX_FACTOR = 1000
#: a resampling ratio whose rate is further than this from the rig's (relative) is refused
MAX_RATE_ERROR = 1e-4
#: ``offset:=start`` averages over this many seconds at the start of the record
START_OFFSET_S = 1.0
#: high-pass order (run forward and backward: twice this order in magnitude, zero phase)
HIGHPASS_ORDER = 2
OFFSET_MODES = ("none", "mean", "start")

#: unit -> (quantity, factor to the SI unit of that quantity); spellings as they appear in RPC III and CSV headers
UNITS: dict[str, tuple[str, float]] = {
    **{u: ("force", 1.0) for u in ("N",)},
    "daN": ("force", 10.0), "kN": ("force", 1e3), "MN": ("force", 1e6), "mN": ("force", 1e-3),
    "lbf": ("force", 4.4482216152605), "kgf": ("force", 9.80665),
    "m": ("length", 1.0), "cm": ("length", 1e-2), "mm": ("length", 1e-3),
    **{u: ("length", 1e-6) for u in ("um", "µm", "μm")}, "in": ("length", 0.0254),
    **{u: ("moment", 1.0) for u in ("N.m", "N*m", "N·m", "Nm", "N-m")},
    **{u: ("moment", 1e3) for u in ("kN.m", "kN*m", "kN·m", "kNm", "kN-m")},
    **{u: ("moment", 1e-3) for u in ("N.mm", "N*mm", "N·mm", "Nmm")},
    **{u: ("acceleration", 1.0) for u in ("m/s^2", "m/s2", "m/s²")}, "g": ("acceleration", 9.80665),
    "m/s": ("velocity", 1.0), "mm/s": ("velocity", 1e-3),
    "rad": ("angle", 1.0), "deg": ("angle", math.pi / 180.0), "°": ("angle", math.pi / 180.0),
}


class UnitError(ValueError):
    """A unit that cannot be converted: ``str()`` says why in one line."""


def unit_factor(unit_from: str, unit_to: str) -> float:
    """The factor that converts a value in ``unit_from`` into ``unit_to`` (1.0 for the same spelling).

    Raises :class:`UnitError` for a unit not in :data:`UNITS` or two units of different quantities.
    """
    a, b = str(unit_from).strip(), str(unit_to).strip()
    if a == b:
        return 1.0
    for u in (a, b):
        if u not in UNITS:
            raise UnitError(f"unit {u!r} is not one iterate converts (known: {', '.join(sorted(set(UNITS)))})")
    (qa, fa), (qb, fb) = UNITS[a], UNITS[b]
    if qa != qb:
        raise UnitError(f"{a!r} is a {qa}, the rig's {b!r} a {qb}")
    return fa / fb


@dataclass(frozen=True)
class RateRatio:
    """Resampling from ``source_hz`` to ``rig_hz`` by ``up / down``."""

    source_hz: float
    rig_hz: float
    up: int
    down: int
    exact: bool

    @property
    def achieved_hz(self) -> float:
        """The rate the resampled record really has (``source_hz * up / down``)."""
        return self.source_hz * self.up / self.down

    @property
    def rate_error(self) -> float:
        """Relative difference of :attr:`achieved_hz` from the rig's rate (0 when exact)."""
        return self.achieved_hz / self.rig_hz - 1.0

    def describe(self) -> str:
        """One line: the ratio and whether it is exact."""
        text = f"{self.source_hz:g} Hz -> {self.rig_hz:g} Hz by {self.up}/{self.down}"
        if self.exact:
            return text + " (exact)"
        return text + (f" (nearest ratio with terms up to {MAX_FACTOR}: the record's rate is "
                       f"{self.achieved_hz:.6f} Hz, {self.rate_error * 1e6:+.2f} ppm from the rig's)")


def _decimal(x: float) -> Fraction:
    """``x`` as the fraction its shortest decimal spelling states (409.6 is 2048/5, not a binary float)."""
    return Fraction(repr(float(x)))


def rate_ratio(source_hz: float, rig_hz: float, max_factor: int = MAX_FACTOR) -> RateRatio:
    """The ratio up/down (coprime, both at most ``max_factor``) that resamples ``source_hz`` to ``rig_hz``.

    Exact when the two rates' decimal spellings have such a ratio (512 -> 256 is 1/2, 409.6 ->
    256 is 5/8, 1000 -> 256 is 32/125); otherwise the best approximation with terms up to
    ``max_factor`` (a continued-fraction convergent, :meth:`fractions.Fraction.limit_denominator`).
    ValueError for a non-positive rate or an approximation further than :data:`MAX_RATE_ERROR`.
    """
    if not (math.isfinite(source_hz) and math.isfinite(rig_hz) and source_hz > 0 and rig_hz > 0):
        raise ValueError(f"sample rates must be positive, got {source_hz!r} and {rig_hz!r}")
    exact = _decimal(rig_hz) / _decimal(source_hz)
    if exact.numerator <= max_factor and exact.denominator <= max_factor:
        return RateRatio(float(source_hz), float(rig_hz), exact.numerator, exact.denominator, True)
    near = exact.limit_denominator(max_factor)
    if near.numerator > max_factor:          # upsampling: bound the numerator instead
        inv = (1 / exact).limit_denominator(max_factor)
        near = Fraction(inv.denominator, inv.numerator)
    ratio = RateRatio(float(source_hz), float(rig_hz), near.numerator, near.denominator, False)
    if near.numerator == 0 or abs(ratio.rate_error) > MAX_RATE_ERROR:
        raise ValueError(f"no ratio with terms up to {max_factor} resamples {source_hz:g} Hz to {rig_hz:g} Hz "
                         f"within {MAX_RATE_ERROR * 1e6:g} ppm")
    return ratio


def resample(data: np.ndarray, ratio: RateRatio) -> np.ndarray:
    """``data`` (samples x channels) resampled by ``ratio`` with :func:`scipy.signal.resample_poly`.

    The anti-aliasing filter is resample_poly's default (Kaiser window, beta 5, cut off at the
    lower Nyquist frequency); the record is extended linearly at its ends (``padtype='line'``),
    so a record that does not start at zero gets no step there. ``ceil(n * up / down)`` samples.
    """
    from scipy.signal import resample_poly     # lazily: importing scipy.signal costs seconds
    x = np.asarray(data, dtype=np.float64)
    if ratio.up == ratio.down:
        return x.copy()
    return resample_poly(x, ratio.up, ratio.down, axis=0, padtype="line")


def offsets(data: np.ndarray, mode: str, sample_rate: float) -> np.ndarray:
    """The per-channel offset ``mode`` removes: the mean (``mean``), the mean over the first
    :data:`START_OFFSET_S` seconds (``start``), or zeros (``none``)."""
    x = np.asarray(data, dtype=np.float64)
    if mode == "none":
        return np.zeros(x.shape[1])
    if mode == "mean":
        return x.mean(axis=0)
    if mode == "start":
        n = max(1, min(x.shape[0], int(round(START_OFFSET_S * sample_rate))))
        return x[:n].mean(axis=0)
    raise ValueError(f"offset mode must be one of {', '.join(OFFSET_MODES)}, got {mode!r}")


def highpass(data: np.ndarray, sample_rate: float, corner_hz: float) -> np.ndarray:
    """``data`` high-passed at ``corner_hz``: a :data:`HIGHPASS_ORDER` Butterworth run forward and
    backward (:func:`scipy.signal.sosfiltfilt`: zero phase, -6 dB at the corner).

    The record is extended at both ends by its odd reflection over three periods of the corner
    (the whole record when shorter), so the filter's start-up transient, which decays with the
    corner's time constant, has died out before the record begins (with scipy's default of a
    few samples it is 10 % of the signal 5 s into a 0.1 Hz high-pass)."""
    from scipy.signal import butter, sosfiltfilt
    if not 0 < corner_hz < 0.5 * sample_rate:
        raise ValueError(f"high-pass corner {corner_hz!r} Hz must lie between 0 and the Nyquist frequency")
    x = np.asarray(data, dtype=np.float64)
    sos = butter(HIGHPASS_ORDER, corner_hz, btype="highpass", fs=sample_rate, output="sos")
    pad = min(x.shape[0] - 1, int(math.ceil(3.0 * sample_rate / corner_hz)))
    return sosfiltfilt(sos, x, axis=0, padlen=pad)


def _above(n: int, sample_rate: float, band_high_hz: float) -> np.ndarray:
    return np.fft.rfftfreq(n, 1.0 / sample_rate) > band_high_hz


def _played(column: np.ndarray, lead: int) -> np.ndarray:
    """One channel as the campaign plays it: ``lead`` zeros before and after."""
    out = np.zeros(column.shape[0] + 2 * lead)
    out[lead:lead + column.shape[0]] = column
    return out


def out_of_band_pct(data: np.ndarray, sample_rate: float, band_high_hz: float, lead: int = 0) -> np.ndarray:
    """Per channel, the RMS over the record of its content above ``band_high_hz``, in percent of the
    channel's RMS: the error floor of a drive limited to the control band (eq 39 of a response that
    matches everything of the played record up to ``band_high_hz`` and has nothing above it).

    The content is taken on the played record: the target with ``lead`` samples of zeros before
    and after (the campaign's lead-in and lead-out), transformed, its lines above the band
    transformed back, and its RMS taken over the target's samples. So a target that starts or
    ends away from zero has the step there counted (no band-limited drive follows it); with
    ``lead=0`` the record is taken as periodic. 0 for an all-zero channel. A channel at a time.
    """
    x = np.asarray(data, dtype=np.float64)
    n = x.shape[0]
    above = _above(n + 2 * lead, sample_rate, band_high_hz)
    out = np.zeros(x.shape[1])
    for c in range(x.shape[1]):
        spec = np.fft.rfft(_played(x[:, c], lead))
        spec[~above] = 0.0
        high = np.fft.irfft(spec, n + 2 * lead)[lead:lead + n]
        total = float(np.dot(x[:, c], x[:, c]))
        out[c] = 100.0 * math.sqrt(float(np.dot(high, high)) / total) if total > 0 else 0.0
    return out


def band_limit(data: np.ndarray, sample_rate: float, band_high_hz: float, lead: int = 0) -> np.ndarray:
    """``data`` with its content above ``band_high_hz`` removed: an FFT low-pass of the played record
    (``lead`` zeros before and after, every line above the band set to zero), its target samples
    kept. A channel at a time. :func:`out_of_band_pct` of the result is 0 to rounding for a record
    that starts and ends at zero; what remains otherwise is the step at its ends."""
    x = np.array(data, dtype=np.float64)
    n = x.shape[0]
    above = _above(n + 2 * lead, sample_rate, band_high_hz)
    for c in range(x.shape[1]):
        spec = np.fft.rfft(_played(x[:, c], lead))
        spec[above] = 0.0
        x[:, c] = np.fft.irfft(spec, n + 2 * lead)[lead:lead + n]
    return x


@dataclass(frozen=True)
class PrepOptions:
    """Which preparation steps run (``iterate``'s ``target_*`` parameters)."""

    resample: bool = True           # a target at another rate is resampled (else refused)
    convert_units: bool = True      # units converted to the rig's by name (else taken as they are)
    offset: str = "none"            # none, mean or start
    highpass_hz: float = 0.0        # 0 = no high-pass
    band_filter: bool = False       # band-limit the target to the control band
    band_high_hz: float = 50.0      # the control band's upper edge

    def __post_init__(self) -> None:
        if self.offset not in OFFSET_MODES:
            raise ValueError(f"offset must be one of {', '.join(OFFSET_MODES)}, got {self.offset!r}")


def _units_step(th: TimeHistory, rig_units: Sequence[str], convert: bool) -> tuple[np.ndarray, dict[str, Any]]:
    data, step = th.data, {"step": "units", "applied": False}
    if not convert:
        return data, {**step, "why": "target_convert_units is false: values taken as they are"}
    channels: dict[str, Any] = {}
    factors = np.ones(th.num_channels)
    for c, (name, unit, rig_unit) in enumerate(zip(th.channel_names, th.units, rig_units)):
        if not str(unit).strip() or not str(rig_unit).strip():
            channels[name] = {"from": unit, "to": rig_unit, "factor": 1.0, "note": "unit not stated: taken as is"}
            continue
        try:
            factors[c] = unit_factor(unit, rig_unit)
        except UnitError as exc:
            raise InputError(th.source, f"channel {name}", f"{exc}; the rig's response unit is {rig_unit!r}") from None
        channels[name] = {"from": unit, "to": rig_unit, "factor": float(factors[c])}
    if np.all(factors == 1.0):
        return data, {**step, "channels": channels, "why": "already in the rig's units"}
    return data * factors[None, :], {**step, "applied": True, "channels": channels}


def _resample_step(data: np.ndarray, th: TimeHistory, rig_rate: float, allowed: bool) -> tuple[np.ndarray, dict]:
    step: dict[str, Any] = {"step": "resample", "applied": False, "from_hz": th.sample_rate, "to_hz": rig_rate}
    if math.isclose(th.sample_rate, rig_rate, rel_tol=1e-6):
        return data, {**step, "why": "already at the rig's sample rate"}
    if not allowed:
        raise InputError(th.source, "sample_rate", f"target is sampled at {th.sample_rate:g} Hz, the rig runs at "
                         f"{rig_rate:g} Hz (target_resample:=true resamples it)")
    try:
        ratio = rate_ratio(th.sample_rate, rig_rate)
    except ValueError as exc:
        raise InputError(th.source, "sample_rate", str(exc)) from None
    out = resample(data, ratio)
    return out, {**step, "applied": True, "up": ratio.up, "down": ratio.down, "exact": ratio.exact,
                 "achieved_hz": ratio.achieved_hz, "rate_error_ppm": ratio.rate_error * 1e6,
                 "samples": [int(data.shape[0]), int(out.shape[0])], "ratio": ratio.describe(),
                 "filter": "scipy.signal.resample_poly: polyphase FIR, Kaiser window beta 5, cut off at the "
                           "lower Nyquist frequency, ends extended linearly"}


def prepare_target(th: TimeHistory, rig_rate: float, rig_units: Sequence[str],
                   options: PrepOptions, lead_s: float = 0.0) -> tuple[TimeHistory, dict[str, Any]]:
    """The target as the campaign takes it (the rig's units and rate, offsets and drift removed,
    band-limited when asked) and the report of what was done: every step by name with
    ``applied`` and what it did or why not, and the out-of-band floor per channel
    (``out_of_band``: before and, with ``band_filter``, after the band filter).

    ``th`` must already have the rig's channels in the rig's order (``rig_units`` per channel);
    ``lead_s``: the campaign's lead-in and lead-out, over which the floor and the band filter
    take the played record (:func:`out_of_band_pct`).
    InputError (naming the file and the channel or field) for a unit or rate that cannot be prepared.
    """
    names = list(th.channel_names)
    data, units = _units_step(th, rig_units, options.convert_units)
    steps = [units]
    data, step = _resample_step(data, th, float(rig_rate), options.resample)
    steps.append(step)
    fs = float(rig_rate) if step["applied"] else th.sample_rate
    off = offsets(data, options.offset, fs)
    steps.append({"step": "offset", "mode": options.offset, "applied": options.offset != "none",
                  **({"removed": dict(zip(names, off.tolist()))} if options.offset != "none" else {})})
    data = data - off[None, :] if options.offset != "none" else data
    if options.highpass_hz > 0:
        data = highpass(data, fs, options.highpass_hz)
    steps.append({"step": "highpass", "applied": options.highpass_hz > 0, "corner_hz": options.highpass_hz,
                  **({"filter": f"Butterworth order {HIGHPASS_ORDER}, forward and backward (zero phase)"}
                     if options.highpass_hz > 0 else {})})
    lead = int(round(lead_s * fs))
    floor = out_of_band_pct(data, fs, options.band_high_hz, lead)
    oob: dict[str, Any] = {"band_high_hz": options.band_high_hz, "lead_samples": lead,
                           "floor_pct": dict(zip(names, floor.tolist()))}
    if options.band_filter:
        data = band_limit(data, fs, options.band_high_hz, lead)
        oob["after_band_filter_pct"] = dict(zip(names, out_of_band_pct(data, fs, options.band_high_hz, lead).tolist()))
    steps.append({"step": "band_filter", "applied": options.band_filter, "band_high_hz": options.band_high_hz,
                  **({"filter": "FFT: every line above band_high_hz set to zero"} if options.band_filter else {})})
    out = TimeHistory(data=data, sample_rate=fs, channel_names=th.channel_names,
                      units=tuple(units.get("channels", {}).get(n, {}).get("to", u) if options.convert_units else u
                                  for n, u in zip(names, th.units)), source=th.source)
    return out, {"source": th.source, "samples": int(out.num_samples), "sample_rate": fs, "steps": steps,
                 "out_of_band": oob}


def floor_of(report: dict[str, Any]) -> dict[str, float]:
    """The out-of-band floor per channel that the campaign's target has (after the band filter when it ran)."""
    oob = report["out_of_band"]
    return dict(oob.get("after_band_filter_pct") or oob["floor_pct"])


def unreachable(floor_pct: dict[str, float], tolerances: Sequence[float]) -> list[tuple[str, float, float]]:
    """The channels whose tolerance (eq 39, %) is not above their floor: (channel, floor %, tolerance %)."""
    return [(name, f, float(t)) for (name, f), t in zip(floor_pct.items(), tolerances) if float(t) <= f]
