"""The one explicit campaign state, and its checkpoint file (one ``.npz``, no pickle).

Everything a campaign needs to continue exactly where it stopped: the phase, the last
accepted drive and response, the FRF estimate and the impedance as updated (only where the
method updates it, ``CampaignConfig.updates_impedance``: otherwise it is rebuilt from the
estimate, 0.39 GiB less to write per playout at 24 channels x 30 min), the update
strategy's memory (gains, plans, a step in progress), the playout counters, the RNG state
and the iteration history. :func:`save_state` writes it atomically (temporary file, fsync,
rename) as numpy arrays plus one JSON document stored as a byte array; :func:`load_state`
reads it back with ``allow_pickle=False``.
"""
from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field, fields
from typing import Any, Optional

import numpy as np

from ..atomic import atomic_open
from ..frf import FrfEstimate
from ..impedance import Impedance
from .config import CampaignConfig

FORMAT = "ilc_drivefile.campaign_state/1"
#: the purposes a playout is counted under ("rejected": an iteration the safeguard rejected)
PURPOSES = ("identification", "initial", "estimating", "iteration", "rejected")
PHASES = ("identify", "initial", "iterate", "done")


@dataclass
class StrategyMemory:
    """What an update strategy carries from one playout to the next (flat, serialisable).

    QNILC uses all of it; the classical update none. ``pending`` says where the strategy is:
    "" (the next step starts from the last accepted iteration), "estimating" (an estimating
    playout is due), "begin" (its gains are measured, the step is due) or "step" (a step is
    due: the first play or the replay of a rejected one).
    """

    pending: str = ""
    direction: Optional[np.ndarray] = None     # d of the step in progress (drive samples x channels)
    gains: Optional[np.ndarray] = None         # gains the step plays
    equiv: Optional[np.ndarray] = None         # the same expressed along Z e (reported)
    lam: float = 0.0                           # estimating step in flight
    err_old: float = 0.0                       # total error before the step
    attempts: int = 0                          # plays of the current step so far
    halvings: int = 0                          # times the current step was halved (backtracking)
    plan_direction: Optional[np.ndarray] = None  # a step planned without an estimating playout
    plan_gains: Optional[np.ndarray] = None
    plan_equiv: Optional[np.ndarray] = None
    prior: Optional[np.ndarray] = None         # gains for the next direction (hindsight)
    e0_total: float = 0.0                      # total error of the initial playout
    sec_s: Optional[np.ndarray] = None         # multisecant pairs about u_k: drive changes (m x samples x N)
    sec_dy: Optional[np.ndarray] = None        # and their response changes (m x samples x M)
    coef: Optional[np.ndarray] = None          # the secant coefficients of the step in progress
    planned: bool = False                      # the step in progress is the planned first one (along Z r)
    contact_scale: Optional[np.ndarray] = None  # the error's scale before Z per window x response channel (.contact)
    nonlinearity: Optional[np.ndarray] = None   # per response channel, from the first step (.windowgain)
    window_gain: Optional[np.ndarray] = None    # the next step's error scale per window x response channel (.windowgain)
    windowed: bool = False                      # the step in progress was made with window gains
    channel_ratio: Optional[np.ndarray] = None  # the last pair's hindsight ratio per response channel (.windowgain)
    band_channel_ratio: Optional[np.ndarray] = None  # the same per gain band x response channel
    band_channel_gain: Optional[np.ndarray] = None   # the next step's error scale per band x channel (None: none)
    shape_lines: Optional[np.ndarray] = None    # the planned first step's shape error, in-band lines x channels


@dataclass
class CampaignState:
    """The campaign between two playouts (see the module docstring)."""

    phase: str = "identify"
    iteration: int = -1                        # k of the last accepted iteration (-1: none yet)
    drive: Optional[np.ndarray] = None         # u_k as played
    response: Optional[np.ndarray] = None      # y_k as played
    estimate: Optional[FrfEstimate] = None
    impedance: Optional[Impedance] = None
    playouts: dict[str, int] = field(default_factory=lambda: {p: 0 for p in PURPOSES})
    rng_state: dict[str, Any] = field(default_factory=dict)
    memory: StrategyMemory = field(default_factory=StrategyMemory)
    history: list[dict[str, Any]] = field(default_factory=list)   # per accepted iteration
    converged: bool = False
    stop_reason: str = ""

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def finish(self, reason: str) -> None:
        """Mark the campaign over with ``reason`` (kept if one is already set)."""
        self.phase = "done"
        self.stop_reason = self.stop_reason or reason


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def state_payload(state: CampaignState, config: CampaignConfig,
                  extra: Optional[dict[str, Any]] = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The state as (arrays, JSON-able metadata); ``extra`` is stored with it (e.g. the parameters)."""
    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"format": FORMAT, "config": config.as_dict(), "extra": extra or {}}
    for f in fields(state):
        v = getattr(state, f.name)
        if f.name == "memory":
            mem: dict[str, Any] = {}
            for g in fields(v):
                mv = getattr(v, g.name)
                if isinstance(mv, np.ndarray):
                    arrays[f"memory.{g.name}"] = mv
                else:
                    mem[g.name] = mv
            meta["memory"] = mem
        elif f.name == "estimate":
            if v is not None:
                for g in ("freqs", "frf", "coherence", "drive_rms", "response_rms"):
                    arrays[f"estimate.{g}"] = getattr(v, g)
                meta["estimate_averages"] = int(v.averages)
        elif f.name == "impedance":
            if v is not None and config.updates_impedance:
                arrays["impedance.lines"] = v.lines
                meta["impedance_samples"] = int(v.num_samples)
        elif isinstance(v, np.ndarray):
            arrays[f.name] = v
        elif v is not None:
            meta[f.name] = v
    return arrays, meta


def save_state(path: str | os.PathLike[str], state: CampaignState, config: CampaignConfig,
               extra: Optional[dict[str, Any]] = None) -> None:
    """Write ``state`` (and ``config``, ``extra``) to ``path`` atomically as one ``.npz``."""
    arrays, meta = state_payload(state, config, extra)
    blob = json.dumps(meta, default=_json_default, allow_nan=True).encode("utf-8")
    arrays["meta.json"] = np.frombuffer(blob, dtype=np.uint8)
    with atomic_open(path) as fh:
        np.savez(fh, **arrays)


def load_state(path: str | os.PathLike[str]) -> tuple[CampaignState, CampaignConfig, dict[str, Any]]:
    """Read a checkpoint: ``(state, config, extra)``; ValueError (one line) if it is not one, and
    nothing else whatever the file holds (what it holds is checked by :mod:`.validate`)."""
    source = os.fspath(path)
    try:
        return _read_state(source)
    except ValueError as exc:
        if str(exc).startswith(source):
            raise
        raise ValueError(f"{source}: not a usable campaign checkpoint ({exc})") from None
    except Exception as exc:  # a field of another type than the reader expects
        raise ValueError(f"{source}: not a usable campaign checkpoint ({type(exc).__name__}: {exc})") from None


def _read_state(source: str) -> tuple[CampaignState, CampaignConfig, dict[str, Any]]:
    try:
        with np.load(source, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{source}: not a readable campaign checkpoint ({exc})") from None
    try:
        meta = json.loads(arrays.pop("meta.json").tobytes().decode("utf-8"))
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{source}: checkpoint without its metadata ({exc})") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{source}: format {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        config = CampaignConfig.from_dict(meta["config"])
        mem = StrategyMemory(**meta.get("memory", {}))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{source}: checkpoint with a bad configuration ({exc})") from None
    for k, v in arrays.items():
        if k.startswith("memory."):
            setattr(mem, k[len("memory."):], v)
    state = CampaignState(memory=mem)
    for f in fields(state):
        if f.name in meta and f.name not in ("memory",):
            setattr(state, f.name, meta[f.name])
    state.drive = arrays.get("drive")
    state.response = arrays.get("response")
    if "estimate.frf" in arrays:
        state.estimate = FrfEstimate(freqs=arrays["estimate.freqs"], frf=arrays["estimate.frf"],
                                     coherence=arrays["estimate.coherence"], drive_rms=arrays["estimate.drive_rms"],
                                     response_rms=arrays["estimate.response_rms"],
                                     averages=int(meta.get("estimate_averages", 0)))
    if "impedance.lines" in arrays:
        state.impedance = Impedance(arrays["impedance.lines"], int(meta["impedance_samples"]))
    return state, config, meta.get("extra", {})
