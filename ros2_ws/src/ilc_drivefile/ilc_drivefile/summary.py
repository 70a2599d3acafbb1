"""The content of a run's ``summary.json`` (README: "summary.json"), as plain JSON values."""
from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np

from .core.campaign import PURPOSES, CampaignResult


def plain(value: Any) -> Any:
    """A JSON-safe copy: numpy to Python, NaN/Inf to None, tuples to lists, enums to values."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return round(v, 9) if math.isfinite(v) else None
    if value is None or isinstance(value, str):
        return value
    if hasattr(value, "value"):
        return plain(value.value)
    return str(value)


def summary_dict(result: CampaignResult, *, rig: str, channel_names: list[str], parameters: dict[str, Any],
                 target_source: str, extra: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """What summary.json holds: method, rig, outcome, playout counts, every iteration, the parameters."""
    cfg = result.config
    counts = {p: int(result.playouts.get(p, 0)) for p in PURPOSES}
    out: dict[str, Any] = {
        "method": cfg.method,
        "rig": rig,
        "sample_rate": result.sample_rate,
        "channel_names": list(channel_names),
        "target": target_source,
        "tolerance_pct": cfg.tolerance_pct,
        "gain": cfg.gain if cfg.method == "classical" else None,
        "qnilc": cfg.qnilc.as_dict() if cfg.method == "qnilc" else None,
        "converged": bool(result.converged),
        "converged_at_iteration": result.converged_at,
        "stop_reason": result.stop_reason,
        "failed": result.failed,
        "failure": None if result.failure is None else {"kind": result.failure.kind,
                                                        "message": result.failure.message},
        "playouts": {**counts, "total": result.total_playouts,
                     "total_with_identification": result.total_playouts + counts["identification"]},
        "iterations": [
            {"k": r.iteration, "rms_error_pct": list(r.rms_error_pct), "max_rms_error_pct": r.max_rms_error_pct,
             "gain": r.gain, "accepted": r.accepted, "playouts_total": r.playouts_total, "signoff": r.signoff}
            for r in result.iterations
        ],
        "limited_steps": result.limited,
        "limits": result.limits,
        "signoff": {"criteria": cfg.signoff.as_dict(),
                    "held": result.iterations[-1].signoff if result.iterations else None},
        "parameters": parameters,
    }
    if extra:
        out.update(extra)
    return plain(out)
