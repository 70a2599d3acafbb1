"""What a run writes into its directory as the campaign goes and at its end, in the order that
keeps what matters: checkpoints and the FRF file as they come; at the end the final drive first,
then the record, the report, and ``summary.json`` last."""
from __future__ import annotations

from typing import Any, Optional

import threading
import time
from dataclasses import replace

import numpy as np

from .core.atomic import OutputError
from .core.campaign import CampaignResult, CampaignState, IterationRecord, Observer
from .core.frf import FrfEstimate
from .core.frf_file import FrfFile, encode_frf
from .core.campaign.checkpoint import save_state
from .core.campaign.driveends import zero_ends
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
        limits = info.drive_limits if info.drive_limits.size == len(info.drive_channels) else None
        return {"data_type": "SHORT_INTEGER", "full_scale": limits}
    return {"data_type": "FLOATING_POINT"}


class RunCheckpoint(Observer):
    """After every playout: the campaign state (checkpoint.npz); after identification: frf.npz.

    ``before_save`` (the record's ``drain``) is called first, so the record on disk always holds
    at least what the checkpoint says is done: a resumed campaign's record lacks nothing.
    """

    def __init__(self, run: RunDirectory, settings: IterateSettings, info: RigInfo, extra: dict[str, Any],
                 before_save: Optional[Any] = None) -> None:
        self.run = run
        self.settings = settings
        self.info = info
        self.extra = extra
        self.before_save = before_save

    def identification_done(self, estimate: FrfEstimate) -> None:
        f = FrfFile(estimate, self.info.sample_rate, tuple(self.info.drive_channels),
                    tuple(self.info.response_channels))
        self.run.write_bytes(FRF_FILE, encode_frf(f))

    def checkpoint(self, state: CampaignState) -> None:
        if self.before_save is not None:
            self.before_save()
        save_state(self.run.file(CHECKPOINT), state, self.settings.config, self.extra)
        if CHECKPOINT not in self.run.outputs:
            self.run.outputs.append(CHECKPOINT)


def written_drive(drive: np.ndarray, taper: Optional[np.ndarray]) -> np.ndarray:
    """The drive as it goes into a file: its ends at exactly zero (:mod:`.core.campaign.driveends`;
    unchanged for every drive the campaign played, which the runner already made so)."""
    return drive if taper is None else zero_ends(drive, taper)


class IterationDrives(Observer):
    """Writes every accepted iteration's drive into the run directory as it comes."""

    def __init__(self, run: RunDirectory, info: RigInfo, options: dict[str, Any],
                 taper: Optional[np.ndarray] = None) -> None:
        self.run = run
        self.info = info
        self.options = options
        self.taper = taper

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        if record.drive is not None:
            self.run.write_drive(f"drive_k{record.iteration:02d}",
                                 drive_history(written_drive(record.drive, self.taper), self.info, "drive"),
                                 **self.options)


def report_header(run: RunDirectory, info: RigInfo, target: TimeHistory, settings: Optional[IterateSettings],
                  target_sha256: str = "") -> dict[str, Any]:
    """What the report's head names: date, rig (model, kernel), target and its sha256, preset, version."""
    from datetime import datetime, timezone
    from importlib import metadata
    try:
        version = metadata.version("ilc_drivefile")
    except metadata.PackageNotFoundError:
        version = "?"
    return {"date": datetime.now(timezone.utc).astimezone().isoformat(timespec="seconds"), "run": run.path.name,
            "rig": info.name, "model": info.model, "kernel": info.kernel, "sample_rate": info.sample_rate,
            "target": target.source, "target_sha256": target_sha256,
            "variant": settings.variant if settings is not None and settings.config.method == "qnilc" else "",
            "version": version}


def write_report_into(run: RunDirectory, result: CampaignResult, target: TimeHistory, info: RigInfo,
                      keep: tuple[str, ...] = (), header: Optional[dict[str, Any]] = None) -> dict[str, Any]:
    """The report's figures and report.md; a figure that fails must not lose the run."""
    limits = info.drive_limits if info.drive_limits.size == len(info.drive_channels) else None
    try:
        rep = write_report(run.path, result, target.data, info.sample_rate, list(target.channel_names),
                           list(target.units), list(info.drive_channels), list(info.drive_units), keep=keep,
                           header=header, drive_limits=limits)
    except OutputError:
        raise
    except Exception as exc:  # matplotlib failing on a figure
        return {"report_error": f"{type(exc).__name__}: {exc}"}
    report = rep.get("report", {})
    for name in list(report.get("figures", {}).values()) + [report.get("markdown", "report.md")]:
        if name not in run.outputs:
            run.outputs.append(name)
    return rep


#: after each drawing the report worker rests this many times as long as the drawing took
REPORT_REST = 1.0


def drawn_key(result: CampaignResult) -> tuple:
    """What a drawn report shows of a result: its iterations, playouts and how it ended."""
    return (len(result.iterations), result.total_playouts, result.stop_reason, bool(result.converged),
            result.failure is None)


class ReportRenderer(Observer):
    """Keeps report.md and its figures current: redrawn in a worker thread after the
    identification and after every accepted iteration, while the rig plays the next drive (the
    latest state only, and after a rest as long as the last drawing took: at most half the time
    drawing when playouts are short).

    So a campaign stopped by a signal has its report already (the 2 s of a clean stop are
    not spent drawing), and a long campaign's report can be read while it runs. Only this
    worker draws until :meth:`final` (matplotlib is not thread-safe). ``live=False``
    (``report_every_iteration:=false``): nothing is drawn before :meth:`final`.
    """

    def __init__(self, run: RunDirectory, target: TimeHistory, info: RigInfo, result: CampaignResult,
                 header: Optional[dict[str, Any]] = None, live: bool = True) -> None:
        self.run, self.target, self.info = run, target, info
        self.header = header
        self.snapshot = result                       # iterations without histories, but the last
        self._pending: Optional[CampaignResult] = None
        self._cond = threading.Condition()
        self._busy = False
        self._closed = False
        self.rendered: Optional[tuple] = None       # drawn_key of the report on disk
        self.fields: dict[str, Any] = {}
        self.keep: tuple[str, ...] = ()               # figures already drawn that cannot change
        self.live = live
        self._thread = threading.Thread(target=self._work, name="report", daemon=True)
        self._thread.start()

    def identification_done(self, estimate: FrfEstimate) -> None:
        self._submit(replace(self.snapshot, estimate=estimate))

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        its = [replace(r, drive=None, response=None) for r in self.snapshot.iterations] + [replace(record)]
        self._submit(replace(self.snapshot, iterations=its, final_drive=record.drive, final_response=record.response,
                             playouts=dict(record.playouts), converged=converged,
                             stop_reason="converged" if converged else "running"))

    def _submit(self, snap: CampaignResult) -> None:
        self.snapshot = snap
        if not self.live:
            return
        with self._cond:
            self._pending = snap
            self._cond.notify_all()

    def _work(self) -> None:
        rest_until = 0.0
        while True:
            with self._cond:
                while not self._closed and (self._pending is None or time.monotonic() < rest_until):
                    self._cond.wait(None if self._pending is None else max(0.0, rest_until - time.monotonic()))
                if self._pending is None:
                    return
                snap, self._pending, self._busy = self._pending, None, True
            t0 = time.monotonic()
            try:
                self.fields = write_report_into(self.run, snap, self.target, self.info, self.keep, self.header)
                self.rendered = drawn_key(snap)
                if snap.estimate is not None:
                    self.keep = ("frf_magnitude", "frf_phase")   # the estimate is fixed once identified
            except OutputError as exc:
                self.fields = {"report_error": str(exc)}
            finally:
                # rest as long as the drawing took: when playouts come faster than the report is drawn
                # (seconds-long records), the campaign is not slowed by drawings that the next
                # iteration supersedes at once; a 30-minute playout still sees every iteration drawn
                rest_until = time.monotonic() + REPORT_REST * (time.monotonic() - t0)
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def _stop_worker(self, timeout_s: float, drain: bool = False) -> bool:
        """Let the worker finish its job (``drain``: and the one waiting) and end; False if it is
        still drawing after the timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            self._closed = True
            if not drain:
                self._pending = None
            self._cond.notify_all()
            while (self._busy or self._pending is not None) and time.monotonic() < deadline:
                self._cond.wait(0.05)
            return not self._busy and self._pending is None

    def final(self, result: CampaignResult, quick: bool) -> dict[str, Any]:
        """The report of the finished campaign. ``quick`` (a stop by a signal): keep what is drawn if it
        shows the last iteration. Otherwise the worker first draws what it was given; when that is this
        very result (a converged campaign: its last iteration), the report on disk is the final one
        and is not drawn a second time; else it is drawn now."""
        idle = self._stop_worker(0.3 if quick else 600.0, drain=not quick)
        up_to_date = self.rendered is not None and self.rendered[0] == len(result.iterations)
        if quick and (up_to_date or not idle):
            # the worker may still be drawing a superseded figure: its temporary file goes
            self.run.remove_temporaries()
            return {**self.fields, "report_iterations": self.rendered[0] if self.rendered else 0}
        self._thread.join(timeout=1.0)
        if idle and self.rendered == drawn_key(result) and "report_error" not in self.fields:
            return self.fields
        return write_report_into(self.run, result, self.target, self.info, self.keep, self.header)


def write_final(run: RunDirectory, result: CampaignResult, target: TimeHistory, info: RigInfo,
                settings: IterateSettings, close_record: Any, report: Optional[ReportRenderer] = None,
                extra: Optional[dict[str, Any]] = None, taper: Optional[np.ndarray] = None) -> None:
    """Final drive, record, report, summary — in that order; OutputError from the first that fails.

    ``taper``: the campaign's (:attr:`~.core.campaign.context.CampaignContext.taper`); the final
    drive is written with its ends at exactly zero (:func:`written_drive`)."""
    fields: dict[str, Any] = {"drive_channels": info.drive_channels, "drive_units": info.drive_units,
                              **(extra or {})}
    if result.final_drive is not None:
        run.write_drive("drive_final", drive_history(written_drive(result.final_drive, taper), info, "drive_final"),
                        **rpc_options(settings, info))
    if run.clip_reports:
        fields["drive_clipping"] = dict(run.clip_reports)
    fields["mcap"] = close_record(result)
    stopped = result.failure is not None and result.failure.kind == "stopped"
    fields.update(report.final(result, quick=stopped) if report is not None
                  else write_report_into(run, result, target, info))
    run.write_summary(summary_dict(result, rig=info.name, channel_names=list(target.channel_names),
                                   parameters=dict(settings.values), target_source=target.source, extra=fields))
