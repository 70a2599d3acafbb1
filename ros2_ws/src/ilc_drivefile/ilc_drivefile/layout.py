"""The Foxglove layout of a campaign record: target vs response per channel, error, drive, convergence.

Panel configs follow Foxglove's Plot panel (docs.foxglove.dev/docs/visualization/panels/plot;
the config type ``PlotConfig`` in the open-source Studio, kept in Lichtblick's
``packages/suite-base/src/panels/Plot/config.ts``): ``paths`` of ``{value, enabled, label,
color, timestampMethod, showLine}``, ``xAxisVal`` one of ``timestamp``, ``index``, ``custom``
(x from a message path, accumulated), ``currentCustom``, with ``xAxisPath = {value, enabled}``;
the panel title is the config key ``foxglovePanelTitle`` (``PANEL_TITLE_CONFIG_KEY`` in
``util/layout.ts``); a series whose value is a number is a horizontal reference line.

The time plots draw the decimated frames (``/campaign/*_frames``) on the campaign timeline,
one window per iteration; the convergence plot draws ``rms_error_pct[i]`` of every
``/campaign/iteration_report`` against its ``iteration`` field.
"""
from __future__ import annotations

import json
import math
import os
from typing import Any, Optional, Sequence

from .core.atomic import atomic_write_text

TITLE_KEY = "foxglovePanelTitle"
_COLORS = ["#4e98e2", "#f5774d", "#61cbff", "#a395e2", "#f7df71", "#5cd6a9", "#e25c8f", "#8fd14f"]
MAX_TIME_PANELS = 6


def _series(value: str, label: str, i: int) -> dict[str, Any]:
    return {"value": value, "label": label, "enabled": True, "timestampMethod": "receiveTime",
            "color": _COLORS[i % len(_COLORS)], "showLine": True}


def plot_panel(title: str, series: list[tuple[str, str]], *, x_path: Optional[str] = None) -> dict[str, Any]:
    """A Plot panel config: time on x, or with ``x_path`` the values of that message path."""
    cfg: dict[str, Any] = {
        TITLE_KEY: title, "paths": [_series(v, lab, i) for i, (v, lab) in enumerate(series)],
        "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
        "showPlotValuesInLegend": False, "isSynced": True, "sidebarDimension": 240, "xAxisVal": "timestamp"}
    if x_path is not None:
        cfg["xAxisVal"] = "custom"
        cfg["xAxisPath"] = {"value": x_path, "enabled": True}
        cfg["isSynced"] = False
    return cfg


def _raw(topic: str, title: str) -> dict[str, Any]:
    return {TITLE_KEY: title, "topicPath": topic, "diffEnabled": False, "diffMethod": "custom",
            "diffTopicPath": "", "showFullMessageForDiff": False}


def _stack(ids: list[str], direction: str) -> Any:
    if len(ids) == 1:
        return ids[0]
    return {"first": ids[0], "second": _stack(ids[1:], direction), "direction": direction,
            "splitPercentage": 100.0 / len(ids)}


def _groups(n: int) -> list[list[int]]:
    per = max(1, math.ceil(n / MAX_TIME_PANELS))
    return [list(range(i, min(n, i + per))) for i in range(0, n, per)]


def foxglove_layout(channel_names: Sequence[str], drive_channels: Optional[Sequence[str]] = None,
                    tolerance_pct: Optional[float] = None) -> dict[str, Any]:
    """The layout (Foxglove's layout JSON) for a record with these response and drive channels."""
    names = list(channel_names)
    drives = list(drive_channels) if drive_channels else [f"drive {i}" for i in range(len(names))]
    cfg: dict[str, Any] = {}
    left = []
    for g, group in enumerate(_groups(len(names))):
        pid = f"Plot!tvr{g}"
        series = []
        for i in group:
            series += [(f"/campaign/target_frames.values[{i}]", f"target {names[i]}"),
                       (f"/campaign/response_frames.values[{i}]", f"response {names[i]}")]
        cfg[pid] = plot_panel(", ".join(names[i] for i in group) + ": target vs response (min/max per frame)",
                              series)
        left.append(pid)
    cfg["Plot!error"] = plot_panel("error: target - response", [
        (f"/campaign/error_frames.values[{i}]", f"error {n}") for i, n in enumerate(names)])
    cfg["Plot!drive"] = plot_panel("drive (as played)", [
        (f"/campaign/drive_frames.values[{i}]", n) for i, n in enumerate(drives)])
    conv = [(f"/campaign/iteration_report.rms_error_pct[{i}]", f"{n} rms error %") for i, n in enumerate(names)]
    if tolerance_pct is not None and math.isfinite(tolerance_pct):
        conv.append((repr(float(tolerance_pct)), "tolerance %"))
    cfg["Plot!convergence"] = plot_panel("convergence: relative RMS error % against iteration k", conv,
                                         x_path="/campaign/iteration_report.iteration")
    cfg["RawMessages!report"] = _raw("/campaign/iteration_report", "iteration report")
    cfg["RawMessages!events"] = _raw("/campaign/events", "campaign events")
    right = _stack(["Plot!error", "Plot!drive", "Plot!convergence", "RawMessages!report"], "column")
    layout = {"first": _stack(left, "column"),
              "second": {"first": right, "second": "RawMessages!events", "direction": "row", "splitPercentage": 80},
              "direction": "row", "splitPercentage": 50}
    return {"configById": cfg, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1, "messageOrder": "receiveTime"}, "layout": layout}


def layout_json(channel_names: Sequence[str], drive_channels: Optional[Sequence[str]] = None,
                tolerance_pct: Optional[float] = None) -> str:
    return json.dumps(foxglove_layout(channel_names, drive_channels, tolerance_pct), indent=2) + "\n"


def write_layout(path: str | os.PathLike, channel_names: Sequence[str],
                 drive_channels: Optional[Sequence[str]] = None, tolerance_pct: Optional[float] = None) -> None:
    """Write the layout JSON atomically (OutputError on failure)."""
    atomic_write_text(path, layout_json(channel_names, drive_channels, tolerance_pct))
