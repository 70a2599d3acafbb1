"""The campaign state's checkpoint file: one ``.npz``, no pickle.

The state (:mod:`.state`) with the impedance as updated only where the method updates it
(``CampaignConfig.updates_impedance``: otherwise it is rebuilt from the estimate, 0.39 GiB less
to write per playout at 24 channels x 30 min), written atomically (temporary file, fsync,
rename) by :func:`save_state` as numpy arrays plus one JSON document stored as a byte array;
:func:`load_state` reads it back with ``allow_pickle=False``. The strategy memory's slots are
stored as ``memory.<slot>.<field>`` arrays and JSON values.
"""
from __future__ import annotations

import json
import os
import zipfile
from dataclasses import fields
from typing import Any, Optional

import numpy as np

from ..atomic import atomic_open
from ..frf import FrfEstimate
from ..impedance import Impedance
from .config import CampaignConfig
from .state import CampaignState, StrategyMemory

FORMAT = "ilc_drivefile.campaign_state/2"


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
            for slot, items in v.as_dicts().items():
                mem[slot] = {}
                for key, mv in items.items():
                    if isinstance(mv, np.ndarray):
                        arrays[f"memory.{slot}.{key}"] = mv
                    else:
                        mem[slot][key] = mv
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
        slots = {str(k): dict(v) for k, v in dict(meta.get("memory", {})).items()}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f"{source}: checkpoint with a bad configuration ({exc})") from None
    for k, v in arrays.items():
        if k.startswith("memory."):
            slot, _, key = k[len("memory."):].partition(".")
            slots.setdefault(slot, {})[key] = v
    mem = StrategyMemory(slots)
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
