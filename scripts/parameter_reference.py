"""The parameter reference (docs/parameters.md), made from the parameter tables the nodes declare.

``reference()`` is the page: for ``iterate`` and for ``rig_sim`` the rows of their ``--help``
(name, type, default, meaning, from the descriptors each node declares:
``ilc_drivefile.parameters.help_rows`` and ``rig_sim.node_params.help_rows``), with a link to
the guide page that explains a parameter where there is one. ``scripts/make_parameter_reference``
writes it; ``tests/test_parameter_reference.py`` checks that the shipped page is what the code
makes.
"""
from __future__ import annotations

import os
import sys
from typing import Any, Iterable

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, ".."))
PAGE = os.path.join(REPO, "docs", "parameters.md")
for _pkg in ("ilc_drivefile", "rig_sim", "rig_contract"):
    _src = os.path.join(REPO, "ros2_ws", "src", _pkg)
    if _src not in sys.path:
        sys.path.append(_src)

#: guide pages (relative to docs/) that explain a parameter at more length
SEE_ALSO = {
    "target_file": "guide/files.md", "sample_rate": "guide/files.md#reading-a-target",
    "channel_map": "guide/files.md#reading-a-target",
    "method": "method.md", "variant": "method.md", "gain": "method.md", "step": "method.md",
    "tolerance_pct": "guide/signoff.md", "channel_tolerance_pct": "guide/signoff.md",
    "damage_ratio_band": "guide/signoff.md", "peak_ratio_band": "guide/signoff.md",
    "nfft": "method.md#the-campaigns-own-scales-corecampaignscalespy",
    "identification_s": "method.md#the-campaigns-own-scales-corecampaignscalespy",
    "rig_namespace": "guide/rigs.md", "rig_name": "guide/rigs.md",
    "resume": "guide/long-campaigns.md", "continue_on_rig": "guide/long-campaigns.md",
    "initial_drive_file": "guide/long-campaigns.md", "frf_from": "guide/long-campaigns.md",
    "drive_format": "guide/files.md#drives", "output_dir": "guide/campaigns.md#the-run-directory-runsstamp-runslatest-points-at-the-newest",
    "target_resample": "guide/files.md#preparing-a-target-for-the-rig",
    "target_convert_units": "guide/files.md#preparing-a-target-for-the-rig",
    "target_offset": "guide/files.md#preparing-a-target-for-the-rig",
    "target_highpass_hz": "guide/files.md#preparing-a-target-for-the-rig",
    "target_band_filter": "guide/files.md#preparing-a-target-for-the-rig",
    "drive_set": "driveset.md",
}
RIG_SIM_SEE_ALSO = {"rig": "rigs.md#rig-models-rig", "drive_limits": "rigs.md#interlocks-reset-and-abort",
                    "response_limits": "rigs.md#interlocks-reset-and-abort", "abort_ramp_s": "rigs.md#interlocks-reset-and-abort"}

HEAD = """# Parameter reference

<!-- Made by scripts/make_parameter_reference from the parameter tables the nodes declare
(ilc_drivefile/parameters.py, rig_sim/node_params.py); do not edit by hand:
tests/test_parameter_reference.py fails when this page and the code differ. -->

Both nodes take ROS parameters: on the command line (`--ros-args -p NAME:=VALUE`), or in a
params file (`--ros-args --params-file FILE`) under the node's name (`ilc_drivefile:` or
`rig_sim:`, then `ros__parameters:`) or `/**`. A name the node does not know is refused (exit 2,
with the closest known name), and so is a value of the wrong type or out of range, in one line
naming the parameter. An integer given for a float parameter is taken as that float. `--help`
prints the same tables and exits without starting a node. What a value does at more length: the
page linked after its meaning.
"""

ITERATE = """
## iterate

`ros2 run ilc_drivefile iterate --ros-args -p NAME:=VALUE ...` ([Running a
campaign](guide/campaigns.md)). Checks that need the rig (the band below its Nyquist frequency,
the identification noise within its drive limits) are made once the rig is found, still before
anything is played or written.
"""

RIG_SIM = """
## rig_sim

`ros2 run rig_sim rig_sim --ros-args -p NAME:=VALUE ...` ([The emulated rigs](rigs.md)). A bad
value is one line `rig_sim: error: parameter …` on stderr and exit 2.
"""


def plain(value: Any) -> str:
    """A default as the table shows it: text quoted, booleans as ROS writes them, numbers as Python."""
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def table(rows: Iterable[Any], see_also: dict[str, str]) -> str:
    """A markdown table of ``--help`` rows (name, kind, default, meaning)."""
    out = ["| parameter | type | default | meaning |", "|---|---|---|---|"]
    for r in rows:
        meaning = _cell(r.meaning)
        if r.name in see_also:
            meaning += f" ([more]({see_also[r.name]}))"
        out.append(f"| `{r.name}` | {r.kind} | `{plain(r.default)}` | {meaning} |")
    return "\n".join(out) + "\n"


def reference() -> str:
    """The whole page, from the code's parameter tables."""
    from ilc_drivefile.parameters import help_rows as iterate_rows
    from rig_sim.node_params import help_rows as rig_sim_rows
    return (HEAD + ITERATE + "\n" + table(iterate_rows(), SEE_ALSO)
            + RIG_SIM + "\n" + table(rig_sim_rows(), RIG_SIM_SEE_ALSO))
