"""``ros2 run ilc_drivefile iterate``: develop a drive file on a rig reached over ROS 2.

Composes the pieces in data-flow order: parameters (checked) -> target (read, matched to the
rig) -> the campaign runner (checked against the rig before anything is played) -> the run
directory (made only then) with its record -> the campaign -> the outputs, final drive first
and ``summary.json`` last. Exit status: see :class:`ExitCode` (README: "Exit status").
"""
from __future__ import annotations

import sys
import threading
from enum import IntEnum
from typing import Any, Optional, TextIO

import rclpy
from rclpy.executors import SingleThreadedExecutor

from .console import ConsoleObserver
from .core.atomic import OutputError
from .core.campaign import CampaignError, CampaignResult, CampaignRunner, IterationRecord, Observer, Observers
from .core.files import check_against_rig, read_time_history
from .core.records import InputError, TimeHistory
from .core.targets import default_target
from .node import IlcNode, ReportPublisher
from .parameters import IterateSettings, ParameterError, check_for_rig
from .recording import CampaignRecording
from .ros_rig import RigError, RigInfo
from .rundir import LAYOUT, RunDirectory, check_output_dir
from .summary import summary_dict
from .layout import foxglove_layout
from .report import write_report


class ExitCode(IntEnum):
    """The exit status of ``iterate`` (and the README's table)."""

    CONVERGED = 0
    NOT_CONVERGED = 1
    BAD_INPUT = 2          # a bad input file or parameter
    RIG = 3                # the rig is missing, dead, tripped, refused a drive or returned garbage
    OUTPUT = 4             # an output could not be written
    SIGINT = 130
    SIGTERM = 143


EXIT_CONVERGED, EXIT_NOT_CONVERGED, EXIT_BAD_INPUT, EXIT_RIG, EXIT_OUTPUT = 0, 1, 2, 3, 4
_FAILURE_EXIT = {"rig": ExitCode.RIG, "output": ExitCode.OUTPUT, "stopped": ExitCode.SIGINT}


def error(err: TextIO, message: Any) -> None:
    """The one line on stderr that says why iterate stops."""
    print(f"iterate: error: {message}", file=err, flush=True)


def load_target(settings: IterateSettings) -> TimeHistory:
    """The target file of the settings (RPC III or CSV), or the embedded default when empty."""
    if not settings.target_file:
        return default_target()
    return read_time_history(settings.target_file, settings.sample_rate or None)


class IterationDrives(Observer):
    """Writes every accepted iteration's drive into the run directory as it comes."""

    def __init__(self, run: RunDirectory, info: RigInfo) -> None:
        self.run = run
        self.info = info

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        if record.drive is not None:
            self.run.write_drive(f"drive_k{record.iteration:02d}", drive_history(record.drive, self.info, "drive"))


def drive_history(data, info: RigInfo, source: str) -> TimeHistory:
    return TimeHistory(data=data, sample_rate=info.sample_rate, channel_names=tuple(info.drive_channels),
                       units=tuple(info.drive_units), source=source)


def prepare(node: IlcNode, err: TextIO) -> tuple[int, Optional[tuple[TimeHistory, RigInfo, CampaignRunner]]]:
    """Every check before anything is played or written: (exit status, what the campaign needs)."""
    s = node.settings
    try:
        check_output_dir(s.output_dir)
        target = load_target(s)
        info = node.rig.wait_for_rig(s.rig_timeout_s)
        target = check_against_rig(target, info.response_channels, info.sample_rate, s.channel_mapping())
        check_for_rig(s, info.sample_rate)
        runner = CampaignRunner(node.rig, target.data, s.config)
    except OutputError as exc:
        error(err, f"output_dir: {exc}")
        return ExitCode.OUTPUT, None
    except (InputError, ParameterError) as exc:
        error(err, exc)
        return ExitCode.BAD_INPUT, None
    except CampaignError as exc:
        error(err, f"parameter {exc}")
        return ExitCode.BAD_INPUT, None
    except RigError as exc:
        error(err, exc)
        return ExitCode.RIG, None
    return ExitCode.CONVERGED, (target, info, runner)


def run_iterate(node: IlcNode, out: TextIO = sys.stdout, extra_observers: tuple[Observer, ...] = (),
                err: TextIO = sys.stderr) -> int:
    """The whole job on a node that an executor spins on another thread; returns the exit status."""
    s = node.settings
    status, ready = prepare(node, err)
    if ready is None:
        return status
    target, info, runner = ready
    try:
        run = RunDirectory.create(s.output_dir)
        run.write_json(LAYOUT, _layout(target, info))
    except OutputError as exc:
        error(err, exc)
        return ExitCode.OUTPUT
    node.get_logger().info(f"rig {info.name!r} at {info.sample_rate:g} Hz, target {target.source} "
                           f"({target.num_samples} samples x {target.num_channels}), method {s.config.method}"
                           + (f" gain {s.config.gain:g}" if s.config.method == "classical" else
                              f" variant {s.variant}") + f", output {run.path}")
    node.publish_target(target.data, target.sample_rate, list(target.channel_names), list(target.units))
    recording = CampaignRecording(node, run, target, info, out=out)
    observers = Observers(*recording.observers, ConsoleObserver(list(target.channel_names), s.config.band, out),
                          ReportPublisher(node, list(target.channel_names)),
                          IterationDrives(run, info) if s.save_iteration_drives else None, *extra_observers)
    try:
        result = runner.run(observers)
    except BaseException:
        recording.close(None)
        raise
    return finish(node, run, recording, result, target, info, out, err)


def _layout(target: TimeHistory, info: RigInfo) -> dict[str, Any]:
    return foxglove_layout(list(target.channel_names), list(info.drive_channels))


def finish(node: IlcNode, run: RunDirectory, recording: CampaignRecording, result: CampaignResult,
           target: TimeHistory, info: RigInfo, out: TextIO, err: TextIO) -> int:
    """Write the outputs (final drive first, summary last) and say how the campaign ended."""
    extra: dict[str, Any] = {"drive_channels": info.drive_channels, "drive_units": info.drive_units}
    try:
        if result.final_drive is not None:
            run.write_drive("drive_final", drive_history(result.final_drive, info, "drive_final"))
        extra["mcap"] = recording.close(result)
        extra.update(_report(run, result, target, info))
        run.write_summary(summary_dict(result, rig=info.name, channel_names=list(target.channel_names),
                                       parameters=dict(node.settings.values), target_source=target.source,
                                       extra=extra))
    except OutputError as exc:
        recording.close(result)
        run.remove_temporaries()
        error(err, f"{exc}; the run in {run.path} is incomplete (no summary.json)")
        return ExitCode.OUTPUT
    if result.failure is not None:
        error(err, f"campaign stopped: {result.stop_reason}; {len(result.iterations)} completed iterations "
                   f"kept in {run.path}")
        return _FAILURE_EXIT.get(result.failure.kind, ExitCode.RIG)
    print(f"iterate: {result.stop_reason}; {result.total_playouts} playouts "
          f"(+{result.playouts['identification']} identification); outputs in {run.path}", file=out, flush=True)
    return ExitCode.CONVERGED if result.converged else ExitCode.NOT_CONVERGED


def _report(run: RunDirectory, result: CampaignResult, target: TimeHistory, info: RigInfo) -> dict[str, Any]:
    """The report's figures and report.md; a figure that fails must not lose the run."""
    try:
        rep = write_report(run.path, result, target.data, info.sample_rate, list(target.channel_names),
                           list(target.units), list(info.drive_channels), list(info.drive_units))
    except OutputError:
        raise
    except Exception as exc:  # matplotlib failing on a figure
        return {"report_error": f"{type(exc).__name__}: {exc}"}
    report = rep.get("report", {})
    run.outputs.extend(list(report.get("figures", {}).values()) + [report.get("markdown", "report.md")])
    return rep


def main(argv: Optional[list[str]] = None) -> int:
    args = sys.argv if argv is None else argv
    rclpy.init(args=args)
    node: Optional[IlcNode] = None
    executor = None
    spin = None
    try:
        try:
            node = IlcNode()
        except ParameterError as exc:
            error(sys.stderr, exc)
            return ExitCode.BAD_INPUT
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin = threading.Thread(target=executor.spin, name="iterate-spin", daemon=True)
        spin.start()
        return run_iterate(node)
    except KeyboardInterrupt:
        print("iterate: interrupted", file=sys.stderr, flush=True)
        return ExitCode.SIGINT
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=2.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        if spin is not None:
            spin.join(timeout=2.0)


if __name__ == "__main__":
    raise SystemExit(main())
