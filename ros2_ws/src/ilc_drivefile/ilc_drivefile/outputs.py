"""What a run writes into its directory as the campaign goes and at its end, in the order that
keeps what matters: checkpoints and the FRF file as they come; at the end the final drive first,
then the record, the report, and ``summary.json`` last."""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .core.atomic import OutputError
from .core.campaign import CampaignResult, CampaignState, IterationRecord, Observer
from .core.frf import FrfEstimate
from .core.frf_file import FrfFile, encode_frf
from .core.campaign.state import save_state
from .core.records import TimeHistory
from .parameters import IterateSettings
from .report import write_report
from .ros_rig import RigInfo
from .rundir import CHECKPOINT, FRF_FILE, RunDirectory
from .summary import summary_dict


def drive_history(data: np.ndarray, info: RigInfo, source: str) -> TimeHistory:
    """A drive array as a time history of the rig's drive channels."""
    return TimeHistory(data=data, sample_rate=info.sample_rate, channel_names=tuple(info.drive_channels),
                       units=tuple(info.drive_units), source=source)


def rpc_options(settings: IterateSettings, info: RigInfo) -> dict[str, Any]:
    """RPC III writer options of ``drive_format``: float, or short integers scaled to the drive limits."""
    if settings.drive_format == "short":
        return {"data_type": "SHORT_INTEGER"}
    return {"data_type": "FLOATING_POINT"}


class RunCheckpoint(Observer):
    """After every playout: the campaign state (checkpoint.npz); after identification: frf.npz."""

    def __init__(self, run: RunDirectory, settings: IterateSettings, info: RigInfo, extra: dict[str, Any]) -> None:
        self.run = run
        self.settings = settings
        self.info = info
        self.extra = extra

    def identification_done(self, estimate: FrfEstimate) -> None:
        f = FrfFile(estimate, self.info.sample_rate, tuple(self.info.drive_channels),
                    tuple(self.info.response_channels))
        self.run.write_bytes(FRF_FILE, encode_frf(f))

    def checkpoint(self, state: CampaignState) -> None:
        save_state(self.run.file(CHECKPOINT), state, self.settings.config, self.extra)
        if CHECKPOINT not in self.run.outputs:
            self.run.outputs.append(CHECKPOINT)


class IterationDrives(Observer):
    """Writes every accepted iteration's drive into the run directory as it comes."""

    def __init__(self, run: RunDirectory, info: RigInfo, options: dict[str, Any]) -> None:
        self.run = run
        self.info = info
        self.options = options

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        if record.drive is not None:
            self.run.write_drive(f"drive_k{record.iteration:02d}", drive_history(record.drive, self.info, "drive"),
                                 **self.options)


def write_report_into(run: RunDirectory, result: CampaignResult, target: TimeHistory, info: RigInfo) -> dict[str, Any]:
    """The report's figures and report.md; a figure that fails must not lose the run."""
    try:
        rep = write_report(run.path, result, target.data, info.sample_rate, list(target.channel_names),
                           list(target.units), list(info.drive_channels), list(info.drive_units))
    except OutputError:
        raise
    except Exception as exc:  # matplotlib failing on a figure
        return {"report_error": f"{type(exc).__name__}: {exc}"}
    report = rep.get("report", {})
    for name in list(report.get("figures", {}).values()) + [report.get("markdown", "report.md")]:
        if name not in run.outputs:
            run.outputs.append(name)
    return rep


def write_final(run: RunDirectory, result: CampaignResult, target: TimeHistory, info: RigInfo,
                settings: IterateSettings, close_record: Any, extra: Optional[dict[str, Any]] = None) -> None:
    """Final drive, record, report, summary — in that order; OutputError from the first that fails."""
    fields: dict[str, Any] = {"drive_channels": info.drive_channels, "drive_units": info.drive_units,
                              **(extra or {})}
    if result.final_drive is not None:
        run.write_drive("drive_final", drive_history(result.final_drive, info, "drive_final"),
                        **rpc_options(settings, info))
    fields["mcap"] = close_record(result)
    fields.update(write_report_into(run, result, target, info))
    run.write_summary(summary_dict(result, rig=info.name, channel_names=list(target.channel_names),
                                   parameters=dict(settings.values), target_source=target.source, extra=fields))
