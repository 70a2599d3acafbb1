"""A target made the rig's: its channels matched to the rig's by name, prepared (units, rate,
offset, drift, band: :mod:`.core.targetprep`), and checked against the tolerance it is to reach.

ROS-free (the rig is its :class:`~.rig_info.RigInfo`), so ``iterate`` and a drive set run the same
checks before anything is played: a tolerance at or below a channel's out-of-band floor (the part
of its RMS above ``band_high_hz``, which no drive limited to the band removes) is refused in one
line naming the channel and the floor, unless ``target_band_filter:=true`` band-limited the target.
"""
from __future__ import annotations

import hashlib
from typing import Any, Optional

import numpy as np

from .core.campaign import CampaignConfig
from .core.files import check_against_rig
from .core.records import InputError, TimeHistory
from .core.targetprep import floor_of, prepare_target, unreachable
from .parameters import IterateSettings
from .rig_info import RigInfo


def samples_digest(th: TimeHistory) -> str:
    """sha256 of a record's samples (float64, little endian) and channel names."""
    h = hashlib.sha256(np.ascontiguousarray(th.data, dtype="<f8").tobytes())
    h.update("\0".join(th.channel_names).encode("utf-8"))
    return h.hexdigest()


def target_for_rig(raw: TimeHistory, info: RigInfo, settings: IterateSettings,
                   mapping: Optional[dict[str, str]] = None) -> tuple[TimeHistory, dict[str, Any]]:
    """The target the campaign iterates on, and the preparation report (what summary.json and the
    report show under ``target_preparation``).

    Channels are matched first (by name or ``channel_map``, at the target's own rate), then prepared
    for the rig's rate and units, then checked: the rate must be the rig's, every channel's
    tolerance must lie above its out-of-band floor. InputError otherwise, naming the file and the
    channel or field.
    """
    matched = check_against_rig(raw, info.response_channels, raw.sample_rate,
                                mapping if mapping is not None else settings.channel_mapping())
    units = list(info.response_units) if len(info.response_units) == matched.num_channels else [""] * matched.num_channels
    target, report = prepare_target(matched, info.sample_rate, units, settings.preparation(),
                                    lead_s(settings.config, info.sample_rate))
    report["source_sha256"] = samples_digest(matched)
    target = check_against_rig(target, info.response_channels, info.sample_rate)   # the rate is the rig's now
    check_floor(target, report, settings)
    return target, report


def lead_s(config: CampaignConfig, sample_rate: float) -> float:
    """The campaign's lead-in (= lead-out) on a rig at ``sample_rate``, s (:mod:`.core.campaign.scales`)."""
    return float(config.scales(sample_rate).lead_s)


def identification_s(config: CampaignConfig, sample_rate: float) -> float:
    """The length of the campaign's identification noise on a rig at ``sample_rate``, s."""
    return float(config.scales(sample_rate).identification_s)


def check_floor(target: TimeHistory, report: dict[str, Any], settings: IterateSettings) -> None:
    """InputError for the first channel whose tolerance is not above its out-of-band floor, unless
    the target was band-limited (``target_band_filter``: what is left then, a step at the target's
    ends, is reported as ``unreachable`` in the report's ``out_of_band``, not refused)."""
    cfg = settings.config
    tolerances = cfg.signoff.tolerances(cfg.tolerance_pct, target.num_channels)
    bad = unreachable(floor_of(report), tolerances)
    if bad and settings.preparation().band_filter:
        report["out_of_band"]["unreachable"] = {name: {"floor_pct": f, "tolerance_pct": t} for name, f, t in bad}
        return
    if not bad:
        return
    name, floor, tol = bad[0]
    raise InputError(target.source, f"channel {name}",
                     f"{floor:.3g} % of its RMS lies above band_high_hz ({cfg.band[1]:g} Hz), an error floor eq 39 "
                     f"cannot go below, and its tolerance is {tol:g} %; target_band_filter:=true band-limits the "
                     "target to the control band")


def preparation_lines(report: Optional[dict[str, Any]]) -> list[str]:
    """One line per step that ran, and the floor: what the console log and the report say."""
    if not report:
        return []
    lines = []
    for step in report.get("steps", []):
        if not step.get("applied"):
            continue
        name = step["step"]
        if name == "units":
            conv = ", ".join(f"{c} {v['from']} -> {v['to']}" for c, v in step.get("channels", {}).items()
                             if v.get("factor", 1.0) != 1.0)
            lines.append(f"units converted: {conv}")
        elif name == "resample":
            lines.append(f"resampled {step['ratio']}: {step['samples'][0]} -> {step['samples'][1]} samples")
        elif name == "offset":
            lines.append(f"offset removed ({step['mode']})")
        elif name == "highpass":
            lines.append(f"high-pass at {step['corner_hz']:g} Hz (drift)")
        elif name == "band_filter":
            lines.append(f"band-limited to {step['band_high_hz']:g} Hz")
    oob = report.get("out_of_band", {})
    floor = ", ".join(f"{c} {v:.3f} %" for c, v in (oob.get("floor_pct") or {}).items())
    lines.append(f"out-of-band floor above {oob.get('band_high_hz', 0):g} Hz: {floor}"
                 + (" (before the band filter)" if oob.get("after_band_filter_pct") else ""))
    return lines

