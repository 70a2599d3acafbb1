"""The report's "Target preparation" section: what was done to the target file before the
campaign (:mod:`ilc_drivefile.core.targetprep`), each step by name, and the out-of-band floor
per channel; in a drive set, which target of which set this is."""
from __future__ import annotations

from typing import Any, Optional


def _step_text(step: dict[str, Any]) -> str:
    name = step["step"]
    if not step.get("applied"):
        why = step.get("why") or "not asked for"
        return f"| {name} | – | {why} |"
    if name == "units":
        what = ", ".join(f"{c}: {v['from']} → {v['to']} (×{v['factor']:g})" for c, v in step["channels"].items())
    elif name == "resample":
        what = f"{step['ratio']}, {step['samples'][0]} → {step['samples'][1]} samples; {step['filter']}"
    elif name == "offset":
        what = f"{step['mode']}: " + ", ".join(f"{c} {v:.6g}" for c, v in step.get("removed", {}).items())
    elif name == "highpass":
        what = f"corner {step['corner_hz']:g} Hz; {step['filter']}"
    else:
        what = f"above {step['band_high_hz']:g} Hz; {step['filter']}"
    return f"| {name} | yes | {what} |"


def preparation_markdown(prep: Optional[dict[str, Any]], member: Optional[dict[str, Any]] = None) -> list[str]:
    """The section's lines (none when there is nothing to say)."""
    lines: list[str] = []
    if member:
        lines += ["## Drive set", "", f"Target {member['index']} of {member['of']} (`{member['name']}`) of the drive "
                  f"set in `{member['set']}`; the set's identification serves every target.", ""]
    if not prep:
        return lines
    lines += ["## Target preparation", "", f"Source `{prep.get('source')}`"
              + (f" (samples sha256 `{prep['source_sha256']}`)" if prep.get("source_sha256") else "")
              + f"; the campaign's target: {prep.get('samples')} samples at {prep.get('sample_rate'):g} Hz.", "",
              "| step | applied | what |", "|---|---|---|"]
    lines += [_step_text(s) for s in prep.get("steps", [])]
    oob = prep.get("out_of_band") or {}
    after = oob.get("after_band_filter_pct") or {}
    lines += ["", f"Out-of-band floor: the part of each channel's RMS above {oob.get('band_high_hz', 0):g} Hz, "
              "which a drive limited to the control band does not reproduce (the least relative RMS error eq 39 "
              "can reach):", "", "| channel | floor % |" + (" after the band filter % |" if after else ""),
              "|---|---|" + ("---|" if after else "")]
    for c, v in (oob.get("floor_pct") or {}).items():
        lines.append(f"| {c} | {v:.3f} |" + (f" {after[c]:.3f} |" if after else ""))
    return lines + [""]
