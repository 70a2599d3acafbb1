"""A loaded checkpoint checked against itself, its parameters, the target and the rig.

:func:`~.state.load_state` refuses a file that is not a checkpoint; a file that loads can still
be wrong (edited by hand, written by another version, damaged inside an array): an array of
another shape, a NaN, a metadata field of another type, a history that contradicts the phase.
A resumed campaign must find that out before anything of its run directory is written, so
every field is checked here, in one line per problem (:class:`CheckpointError`):

* :func:`check_checkpoint` -- the state with itself: phase, iteration and history agree, the
  playout counts are counts, the history entries have the types and ranges the runner writes,
  the RNG state restores, the strategy memory holds finite arrays of a plausible shape and
  scalars of its fields' default types (found by walking the dataclass fields, so it follows
  the memory when it changes), and the stored metadata (``extra``) has its types;
* :func:`check_checkpoint_against` -- the arrays with the campaign to continue: the drive and
  response of the played length for the target and the rig's channels, the FRF estimate and
  the impedance with the rig's channels and sample rate, all finite;
* :func:`check_same_config` -- the stored configuration equals the one its parameters make.

ROS-free; the caller turns the error into its one line (iterate: exit 2, nothing written).
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from .config import CampaignConfig
from .runner import memory_types
from .state import PHASES, PURPOSES, CampaignState, StrategyMemory

#: dimensions a strategy memory array may have
MAX_MEMORY_NDIM = 3


class CheckpointError(ValueError):
    """A checkpoint field that cannot be continued: ``field`` and ``problem`` (one line)."""

    def __init__(self, field_name: str, problem: str) -> None:
        self.field = field_name
        self.problem = problem
        super().__init__(f"{field_name}: {problem}")


@dataclass(frozen=True)
class CampaignFacts:
    """What the continued campaign is: its target's samples and the rig's channels and rate."""

    target_samples: int
    response_channels: int
    drive_channels: int
    sample_rate: float
    lead_s: float = 1.0

    @property
    def played_samples(self) -> int:
        """Samples of every played record: the target with its lead-in and lead-out."""
        return int(self.target_samples + 2 * int(round(self.lead_s * self.sample_rate)))


# -- small type checks ----------------------------------------------------------------------
def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_number(v: Any) -> bool:
    return _is_int(v) or isinstance(v, (float, np.floating))


def _type_name(v: Any) -> str:
    return "an array" if isinstance(v, np.ndarray) else type(v).__name__


def _shape(a: np.ndarray) -> str:
    return "(" + ", ".join(str(d) for d in a.shape) + ("," if a.ndim == 1 else "") + ")"


def _names(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(n, str) for n in value):
        raise CheckpointError(where, f"expected a list of channel names, got {_type_name(value)}")
    return value


# -- the stored metadata --------------------------------------------------------------------
def check_extra(extra: Any) -> None:
    """The metadata iterate stores with the state: parameters, target digest, campaign id, rig."""
    if not isinstance(extra, dict):
        raise CheckpointError("extra", f"expected a mapping, got {_type_name(extra)}")
    params = extra.get("parameters", {})
    if not isinstance(params, dict) or not all(isinstance(k, str) for k in params):
        raise CheckpointError("extra.parameters", f"expected a mapping of parameter names, got {_type_name(params)}")
    for key in ("target_sha256", "campaign_id"):
        if key in extra and not isinstance(extra[key], str):
            raise CheckpointError(f"extra.{key}", f"expected a string, got {_type_name(extra[key])}")
    rig = extra.get("rig", {})
    if not isinstance(rig, dict):
        raise CheckpointError("extra.rig", f"expected a mapping, got {_type_name(rig)}")
    for key in ("name", "model", "kernel"):
        if key in rig and not isinstance(rig[key], str):
            raise CheckpointError(f"extra.rig.{key}", f"expected a string, got {_type_name(rig[key])}")
    for key in ("drive_channels", "response_channels"):
        if key in rig:
            _names(rig[key], f"extra.rig.{key}")
    if "sample_rate" in rig:
        fs = rig["sample_rate"]
        if not _is_number(fs) or not math.isfinite(fs) or fs <= 0:
            raise CheckpointError("extra.rig.sample_rate", f"expected a positive number, got {fs!r}")


# -- the state with itself ----------------------------------------------------------------------
def _check_counts(counts: Any, where: str) -> dict[str, int]:
    if not isinstance(counts, dict):
        raise CheckpointError(where, f"expected a mapping of purpose to count, got {_type_name(counts)}")
    for key, n in counts.items():
        if key not in PURPOSES:
            raise CheckpointError(where, f"unknown purpose {key!r} (known: {', '.join(PURPOSES)})")
        if not _is_int(n) or n < 0:
            raise CheckpointError(f"{where}.{key}", f"expected a count >= 0, got {n!r}")
    return counts


def _check_scalars(state: CampaignState) -> None:
    if not isinstance(state.phase, str) or state.phase not in PHASES:
        raise CheckpointError("phase", f"expected one of {', '.join(PHASES)}, got {state.phase!r}")
    if not _is_int(state.iteration) or state.iteration < -1:
        raise CheckpointError("iteration", f"expected an integer >= -1, got {state.iteration!r}")
    if not isinstance(state.converged, bool):
        raise CheckpointError("converged", f"expected true or false, got {state.converged!r}")
    if not isinstance(state.stop_reason, str):
        raise CheckpointError("stop_reason", f"expected a string, got {_type_name(state.stop_reason)}")
    _check_counts(state.playouts, "playouts")
    if not isinstance(state.rng_state, dict):
        raise CheckpointError("rng_state", f"expected a mapping, got {_type_name(state.rng_state)}")
    if state.rng_state:
        try:
            np.random.default_rng().bit_generator.state = state.rng_state
        except (TypeError, ValueError, KeyError, OverflowError) as exc:
            raise CheckpointError("rng_state", f"not a random generator state ({exc})") from None


def _check_entry(i: int, h: Any, responses: Optional[int], total: dict[str, int]) -> None:
    where = f"history[{i}]"
    if not isinstance(h, dict):
        raise CheckpointError(where, f"expected a mapping, got {_type_name(h)}")
    missing = [k for k in ("k", "rms_error_pct", "gain", "playouts") if k not in h]
    if missing:
        raise CheckpointError(where, f"no {', '.join(missing)}")
    if not _is_int(h["k"]) or h["k"] < 0:
        raise CheckpointError(f"{where}.k", f"expected an iteration >= 0, got {h['k']!r}")
    err = h["rms_error_pct"]
    if not isinstance(err, list) or not err or not all(_is_number(v) and math.isfinite(v) and v >= 0 for v in err):
        raise CheckpointError(f"{where}.rms_error_pct", "expected a list of finite errors >= 0 per channel, "
                              f"got {err!r:.80}")
    if responses is not None and len(err) != responses:
        raise CheckpointError(f"{where}.rms_error_pct", f"{len(err)} channels, the campaign has {responses}")
    if not _is_number(h["gain"]) or math.isinf(h["gain"]):
        raise CheckpointError(f"{where}.gain", f"expected a number (nan for k = 0), got {h['gain']!r}")
    counts = _check_counts(h["playouts"], f"{where}.playouts")
    over = [p for p, n in counts.items() if n > total.get(p, 0)]
    if over:
        raise CheckpointError(f"{where}.playouts", f"{over[0]} {counts[over[0]]} exceeds the campaign's "
                              f"{total.get(over[0], 0)}")
    if h.get("signoff") is not None and not isinstance(h["signoff"], dict):
        raise CheckpointError(f"{where}.signoff", f"expected a mapping, got {_type_name(h['signoff'])}")


def _check_history(state: CampaignState, responses: Optional[int]) -> None:
    if not isinstance(state.history, list):
        raise CheckpointError("history", f"expected a list, got {_type_name(state.history)}")
    previous = -1
    for i, h in enumerate(state.history):
        _check_entry(i, h, responses, state.playouts)
        if h["k"] <= previous:
            raise CheckpointError(f"history[{i}].k", f"{h['k']} after {previous}: iterations must increase")
        previous = h["k"]


def _check_phase(state: CampaignState) -> None:
    """The phase, the iteration, the history and what the state holds agree."""
    st, ph = state, state.phase
    last = st.history[-1]["k"] if st.history else -1
    if last != st.iteration:
        raise CheckpointError("iteration", f"{st.iteration}, but the history's last iteration is {last}")
    if ph in ("identify", "initial") and st.history:
        raise CheckpointError("phase", f"{ph!r} with {len(st.history)} accepted iterations in the history")
    if ph == "identify" and st.estimate is not None:
        raise CheckpointError("phase", "'identify' with an FRF estimate already made")
    if ph in ("initial", "iterate") and st.estimate is None:
        raise CheckpointError("estimate", f"missing in phase {ph!r}")
    if ph == "iterate" and (st.drive is None or st.response is None or not st.history):
        raise CheckpointError("phase", "'iterate' without an accepted drive, its response and its history")
    if (st.drive is None) != (st.response is None):
        raise CheckpointError("drive" if st.drive is None else "response", "missing while the other is stored")
    if st.history and st.drive is None:
        raise CheckpointError("drive", f"missing for the accepted iteration {st.iteration}")


def _check_memory_value(where: str, value: Any, default: Any, channels: set[int], longest: Optional[int]) -> None:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        _check_memory(value, channels, longest, where)
        return
    if isinstance(value, np.ndarray):
        if default is not None and not isinstance(default, np.ndarray):
            raise CheckpointError(where, f"expected {type(default).__name__}, got an array")
        _check_memory_array(where, value, channels, longest)
        return
    if value is None:
        if default is not None:
            raise CheckpointError(where, f"expected {type(default).__name__}, got none")
        return
    if default is None:
        raise CheckpointError(where, f"expected an array or none, got {_type_name(value)}")
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = _is_int(value)
    elif isinstance(default, float):
        ok = _is_number(value)
    else:
        ok = isinstance(value, type(default))
    if not ok:
        raise CheckpointError(where, f"expected {type(default).__name__}, got {_type_name(value)} {value!r:.40}")


def _check_memory_array(where: str, a: np.ndarray, channels: set[int], longest: Optional[int]) -> None:
    if a.dtype.kind not in "biufc":
        raise CheckpointError(where, f"an array of {a.dtype}, expected numbers")
    if not 1 <= a.ndim <= MAX_MEMORY_NDIM:
        raise CheckpointError(where, f"an array of {a.ndim} dimensions {_shape(a)}, expected 1 to {MAX_MEMORY_NDIM}")
    if a.size == 0:
        raise CheckpointError(where, f"an empty array {_shape(a)}")
    if longest is not None and max(a.shape) > longest:
        raise CheckpointError(where, f"shape {_shape(a)} is longer than the campaign's records ({longest} samples)")
    if a.ndim >= 2 and channels and not channels.intersection(a.shape):
        raise CheckpointError(where, f"shape {_shape(a)}: no axis is a channel count "
                              f"({' or '.join(str(c) for c in sorted(channels))})")
    if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
        raise CheckpointError(where, "contains NaN or Inf")


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:      # type: ignore[misc]
        return f.default_factory()                        # type: ignore[misc]
    return None


def _check_memory(memory: Any, channels: set[int], longest: Optional[int], where: str = "memory",
                  slots: Optional[dict[str, type]] = None) -> None:
    """Every slot of the strategy memory, each walked field by field over its dataclass (a slot
    read from a checkpoint is first made its part's dataclass, ``slots``: name -> class)."""
    if isinstance(memory, StrategyMemory):
        for name in list(memory.slots):
            cls = (slots or {}).get(name)
            if slots is not None and cls is None:
                raise CheckpointError(f"{where}.{name}", "not a part of this campaign's method")
            value = memory.slots[name]
            if cls is not None:
                try:
                    value = memory.slot(name, cls)
                except (ValueError, TypeError) as exc:
                    raise CheckpointError(f"{where}.{name}", str(exc)) from None
            if not isinstance(value, dict):        # (a slot still as read is checked when its part binds it)
                _check_memory(value, channels, longest, f"{where}.{name}")
        return
    if not dataclasses.is_dataclass(memory) or isinstance(memory, type):
        raise CheckpointError(where, f"expected the strategy's memory, got {_type_name(memory)}")
    for f in dataclasses.fields(memory):
        value = getattr(memory, f.name)
        if isinstance(value, dict):
            for key, item in value.items():
                _check_memory_value(f"{where}.{f.name}.{key}", item, None, channels, longest)
            continue
        _check_memory_value(f"{where}.{f.name}", value, _default(f), channels, longest)


def _stored_channels(extra: Any) -> tuple[Optional[int], Optional[int]]:
    rig = extra.get("rig", {}) if isinstance(extra, dict) else {}
    drives, responses = rig.get("drive_channels"), rig.get("response_channels")
    return (len(drives) if isinstance(drives, list) else None, len(responses) if isinstance(responses, list) else None)


def check_checkpoint(state: CampaignState, config: CampaignConfig, extra: Any) -> None:
    """The checkpoint with itself (see the module docstring); CheckpointError naming the field."""
    if not isinstance(state, CampaignState):
        raise CheckpointError("state", f"expected a campaign state, got {_type_name(state)}")
    if not isinstance(config, CampaignConfig):
        raise CheckpointError("config", f"expected a campaign configuration, got {_type_name(config)}")
    check_extra(extra)
    drives, responses = _stored_channels(extra)
    _check_scalars(state)
    _check_history(state, responses)
    _check_phase(state)
    longest = max([a.shape[0] for a in (state.drive, state.response) if isinstance(a, np.ndarray) and a.ndim]
                  or [0]) or None
    _check_memory(state.memory, {c for c in (drives, responses) if c}, longest, slots=memory_types(config))


# -- the state with the campaign it continues -----------------------------------------------------
def _check_array(where: str, a: Any, shape: tuple[int, ...], kinds: str = "f") -> np.ndarray:
    if not isinstance(a, np.ndarray):
        raise CheckpointError(where, f"expected an array, got {_type_name(a)}")
    if a.dtype.kind not in kinds:
        raise CheckpointError(where, f"an array of {a.dtype}, expected {'complex' if kinds == 'c' else 'real'} numbers")
    if a.shape != shape:
        raise CheckpointError(where, f"shape {_shape(a)}, expected {_shape(np.empty(shape))} for this target and rig")
    if not np.all(np.isfinite(a)):
        raise CheckpointError(where, "contains NaN or Inf")
    return a


def _check_estimate(state: CampaignState, facts: CampaignFacts) -> None:
    est = state.estimate
    if est is None:
        return
    m, n, fs = facts.response_channels, facts.drive_channels, facts.sample_rate
    freqs = est.freqs
    if not isinstance(freqs, np.ndarray) or freqs.ndim != 1 or freqs.size < 2:
        raise CheckpointError("estimate.freqs", f"expected at least 2 frequency lines, got {_type_name(freqs)} "
                              f"{getattr(freqs, 'shape', '')}")
    f_lines = int(freqs.size)
    _check_array("estimate.freqs", freqs, (f_lines,), "fi")
    if freqs[0] < 0 or np.any(np.diff(freqs) <= 0) or freqs[-1] > 0.5 * fs * (1 + 1e-9):
        raise CheckpointError("estimate.freqs", f"expected increasing lines in [0, {0.5 * fs:g}] Hz (the rig's "
                              f"Nyquist frequency), got {freqs[0]:g} to {freqs[-1]:g} Hz")
    _check_array("estimate.frf", est.frf, (f_lines, m, n), "c")
    coh = _check_array("estimate.coherence", est.coherence, (f_lines, m))
    if np.any(coh < -1e-9) or np.any(coh > 1 + 1e-6):
        raise CheckpointError("estimate.coherence", f"values from {coh.min():g} to {coh.max():g}, expected 0 to 1")
    for where, a, c in (("estimate.drive_rms", est.drive_rms, n), ("estimate.response_rms", est.response_rms, m)):
        if np.any(_check_array(where, a, (c,)) < 0):
            raise CheckpointError(where, "a negative RMS")
    if not _is_int(est.averages) or est.averages < 0:
        raise CheckpointError("estimate.averages", f"expected a count >= 0, got {est.averages!r}")


def check_checkpoint_against(state: CampaignState, config: CampaignConfig, facts: CampaignFacts) -> None:
    """The state's arrays with the target and the rig of the campaign that continues it."""
    n_played = facts.played_samples
    m, n = facts.response_channels, facts.drive_channels
    if state.drive is not None:
        _check_array("drive", state.drive, (n_played, n))
    if state.response is not None:
        _check_array("response", state.response, (n_played, m))
    for i, h in enumerate(state.history):
        if len(h["rms_error_pct"]) != m:
            raise CheckpointError(f"history[{i}].rms_error_pct", f"{len(h['rms_error_pct'])} channels, the "
                                  f"target has {m}")
    _check_estimate(state, facts)
    imp = state.impedance
    if imp is not None:
        lines = imp.lines
        total = n_played // 2 + 1
        if imp.num_samples != n_played:
            raise CheckpointError("impedance", f"made for records of {imp.num_samples} samples, the campaign "
                                  f"plays {n_played}")
        if not isinstance(lines, np.ndarray) or lines.ndim != 3 or not 1 <= lines.shape[0] <= total:
            raise CheckpointError("impedance.lines", f"expected (lines <= {total}, {n}, {m}), got "
                                  f"{getattr(lines, 'shape', _type_name(lines))}")
        _check_array("impedance.lines", lines, (lines.shape[0], n, m), "c")
    _check_memory(state.memory, {m, n}, n_played)


def _plain_config(config: CampaignConfig) -> Any:
    return json.loads(json.dumps(config.as_dict(), default=str))


def check_same_config(stored: CampaignConfig, expected: CampaignConfig) -> None:
    """The configuration stored in the checkpoint equals the one its stored parameters make."""
    a, b = _plain_config(stored), _plain_config(expected)
    if a == b:
        return
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            raise CheckpointError(f"config.{key}", f"{a.get(key)!r:.60} differs from {b.get(key)!r:.60}, what the "
                                  "checkpoint's parameters make (written by another version, or edited)")


def validate_checkpoint(state: CampaignState, config: CampaignConfig, extra: Any,
                        facts: Optional[CampaignFacts] = None, expected: Optional[CampaignConfig] = None) -> None:
    """Every check of this module at once: with itself, with the campaign ``facts`` describe (when
    given) and with the configuration its parameters make (``expected``, when given)."""
    check_checkpoint(state, config, extra)
    if facts is not None:
        check_checkpoint_against(state, config, facts)
    if expected is not None:
        check_same_config(config, expected)
