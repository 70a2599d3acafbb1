"""``ros2 run ilc_drivefile iterate``: develop a drive file on a rig reached over ROS 2.

Composes the pieces in data-flow order: parameters (the node checks them) -> every check
before anything is played or written (:mod:`.preparation`) -> the run directory (made, or
reopened to resume) with its record and checkpoints -> the campaign -> the outputs, final
drive first and ``summary.json`` last (:mod:`.outputs`). SIGINT/SIGTERM abort the playout in
flight and write the outputs. Exit status: :class:`ExitCode` (README: "Exit status").
"""
from __future__ import annotations

import os
import sys
import threading
from enum import IntEnum
from typing import Any, Optional, TextIO

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from .console import ConsoleObserver
from .core.atomic import OutputError
from .core.campaign import CampaignError, CampaignResult, Observer, Observers
from .core.records import InputError
from .layout import foxglove_layout
from .node import IlcNode, ReportPublisher
from .outputs import IterationDrives, ReportRenderer, RunCheckpoint, report_header, rpc_options, write_final
from .parameters import ParameterError
from .preparation import Prepared, prepare, rig_identity
from .recording import CampaignRecording
from .rigtarget import preparation_lines
from .ros_rig import RigError
from .rundir import LAYOUT, RunDirectory
from .runlog import EchoLogger, echo_wanted
from .setplan import wants_set
from .setrun import run_set
from .stop import StopRequest
from .streams import console, reopen_closed_fds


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


def error(err: TextIO, message: Any, log: Optional[EchoLogger] = None) -> None:
    """The one line on stderr that says why iterate stops (also into the run's log, once a node exists)."""
    print(f"iterate: error: {message}", file=err, flush=True)
    if log is not None:
        log.record_error(f"iterate: error: {message}")


def checked(node: IlcNode, err: TextIO, stop: Optional[StopRequest]) -> tuple[int, Optional[Prepared]]:
    """:func:`.preparation.prepare` with its exceptions turned into one line and an exit status."""
    log = node.get_logger()
    try:
        return ExitCode.CONVERGED, prepare(node.rig, node.settings, stop)
    except OutputError as exc:
        error(err, f"output_dir: {exc}", log)
        return ExitCode.OUTPUT, None
    except (InputError, ParameterError, CampaignError) as exc:
        error(err, exc, log)
        return ExitCode.BAD_INPUT, None
    except RigError as exc:
        error(err, exc, log)
        return ExitCode.RIG, None


def open_run(p: Prepared) -> RunDirectory:
    """A new run directory with its layout, or the resumed one reopened (its lock taken in preparation)."""
    if p.resume_dir is not None:
        return RunDirectory.reopen(p.resume_dir, p.lock)
    run = RunDirectory.create(p.settings.output_dir)
    try:
        run.write_json(LAYOUT, foxglove_layout(list(p.target.channel_names), list(p.info.drive_channels),
                                              p.settings.config.tolerance_pct))
    except BaseException:
        run.release()
        raise
    return run


def run_iterate(node: IlcNode, out: TextIO = sys.stdout, extra_observers: tuple[Observer, ...] = (),
                err: TextIO = sys.stderr, stop: Optional[StopRequest] = None) -> int:
    """The whole job on a node that an executor spins on another thread; returns the exit status.

    ``out`` and ``err`` are console streams: once one cannot be written (a closed pipe), the
    console goes silent and the campaign and its files go on (:mod:`.streams`)."""
    out, err = console(out), console(err)
    if wants_set(node.settings):
        return run_set(node, out, err, stop, _run_in, extra_observers)
    status, p = checked(node, err, stop)
    if p is None:
        return status
    try:
        run = open_run(p)
    except OutputError as exc:
        if p.lock is not None:
            p.lock.release()
        error(err, exc, node.get_logger())
        return ExitCode.OUTPUT
    try:
        return _run_in(node, run, p, out, extra_observers, err, stop)
    finally:
        run.release()


def _run_in(node: IlcNode, run: RunDirectory, p: Prepared, out: TextIO, extra_observers: tuple[Observer, ...],
            err: TextIO, stop: Optional[StopRequest]) -> int:
    """The campaign in its run directory (owned by this process until it returns)."""
    s, info, target = p.settings, p.info, p.target
    node.settings = s                 # a resumed campaign's own settings, for its reports
    node.get_logger().info(f"rig {info.name!r} at {info.sample_rate:g} Hz, target {target.source} "
                           f"({target.num_samples} samples x {target.num_channels}), method {s.config.method}"
                           + (f" gain {s.config.gain:g}" if s.config.method == "classical" else f" variant {s.variant}")
                           + (f", resuming {run.path}" if p.resume_dir else f", output {run.path}")
                           + (f", continuing {p.continued_from} on this rig (identified again)"
                              if p.continued_from else ""))
    if p.preparation and any(step.get("applied") for step in p.preparation.get("steps", [])):
        for line in preparation_lines(p.preparation):
            node.get_logger().info(f"target: {line}")
    node.publish_target(target.data, target.sample_rate, list(target.channel_names), list(target.units))
    campaign_id = p.campaign_id or node.campaign_id
    try:
        recording = CampaignRecording(node, run, target, info, out=out, settings=s, campaign_id=campaign_id,
                                      target_name=(p.set_member or {}).get("name", ""))
    except OutputError as exc:
        error(err, exc, node.get_logger())
        return ExitCode.OUTPUT
    extra = {"parameters": s.values, "target_sha256": p.target_sha256, "campaign_id": campaign_id,
             "rig": {**rig_identity(info), "drive_channels": info.drive_channels,
                     "response_channels": info.response_channels, "sample_rate": info.sample_rate}}
    if p.continued_from:
        extra["continued_from"] = p.continued_from
    header = {**report_header(run, info, target, s, p.target_sha256), "preparation": p.preparation,
              "drive_set": p.set_member}
    report = ReportRenderer(run, target, info, CampaignResult(config=s.config, sample_rate=info.sample_rate), header,
                            live=s.live_report)
    observers = Observers(*recording.observers, ConsoleObserver(list(target.channel_names), s.config.band, out,
                                                                     node.get_logger().record),
                          ReportPublisher(node, list(target.channel_names)),
                          RunCheckpoint(run, s, info, extra, before_save=recording.drain),
                          IterationDrives(run, info, rpc_options(s, info), p.runner.ctx.taper)
                          if s.save_iteration_drives else None,
                          LimitReporter(node), report, *extra_observers)
    try:
        result = p.runner.run(observers)
    except BaseException:
        recording.close(None)
        raise
    code = finish(run, recording, report, result, p, out, err, stop, node.get_logger())
    for text in run.clip_reports.values():
        node.get_logger().warning(text)
    return code


class LimitReporter(Observer):
    """A step scaled back to keep the rig's limits: one warning through the logger."""

    def __init__(self, node: IlcNode) -> None:
        self.node = node

    def step_limited(self, purpose: str, iteration: int, limit: Any, channel: str) -> None:
        what = "predicted response" if limit.kind == "response" else "drive"
        beyond = sum(sum(c.values()) for c in limit.samples.values())
        how = (f"projected onto its limit on {beyond} samples" if limit.scale >= 1.0
               else f"scaled to {limit.scale:.3f}")
        self.node.get_logger().warning(f"{purpose} k={iteration}: step {how} to keep the {what} of {channel} "
                                       f"within its limit")


def finish(run: RunDirectory, recording: CampaignRecording, report: ReportRenderer, result: CampaignResult,
           p: Prepared, out: TextIO, err: TextIO, stop: Optional[StopRequest], log: Optional[EchoLogger] = None) -> int:
    """Write the outputs and say how the campaign ended (on the console and into the run's log); the exit status."""
    try:
        write_final(run, result, p.target, p.info, p.settings, recording.close, report, taper=p.runner.ctx.taper,
                    extra={k: v for k, v in (("target_preparation", p.preparation), ("drive_set", p.set_member))
                           if v is not None})
    except OutputError as exc:
        try:
            recording.close(result)
        except OSError:
            pass
        run.remove_temporaries()
        what = "no new summary.json; the previous one is out of date" if p.resume_dir else "no summary.json"
        error(err, f"{exc}; the run in {run.path} is incomplete ({what})", log)
        return ExitCode.OUTPUT
    if result.failure is not None:
        error(err, f"campaign stopped: {result.stop_reason}; {len(result.iterations)} completed iterations "
                   f"kept in {run.path}" + ("; resume:=" + (p.resume_as or str(run.path))
                                            if result.failure.kind == "stopped" else ""),
              log)
        if result.failure.kind == "stopped":
            return stop.exit_code() if stop is not None else ExitCode.SIGINT
        return ExitCode.OUTPUT if result.failure.kind == "output" else ExitCode.RIG
    line = (f"iterate: {result.stop_reason}; {result.total_playouts} playouts "
            f"(+{result.playouts['identification']} identification); outputs in {run.path}")
    print(line, file=out, flush=True)
    if log is not None:
        log.record(line)
    return ExitCode.CONVERGED if result.converged else ExitCode.NOT_CONVERGED


def main(argv: Optional[list[str]] = None) -> int:
    """The executable: run, then leave at once with the exit status (see :func:`_leave`)."""
    code = _main(argv)
    _leave(int(code))
    return int(code)   # not reached


def _leave(code: int) -> None:
    """Flush and exit without the interpreter's finalisation.

    Every output is written, closed and fsync'ed by now. Finalising the interpreter would
    tear down DDS threads and a report worker that may still be drawing a superseded figure,
    which can take seconds or abort (std::terminate) on the way out; a stop must be quick.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


SUMMARY = ("Develops a drive file on the rig found on the ROS graph: checks the parameters, the target and the "
           "rig, identifies the rig, iterates (QNILC by default, or classical ILC) until every channel's relative "
           "RMS error is below the tolerance or the iteration limit, and writes runs/<stamp>/ (summary.json, "
           "drive_final.drv/.csv, campaign.mcap, report.md). --help plays nothing and contacts no rig.")
EPILOG = ("exit status: 0 converged; 1 not converged; 2 bad input or parameter (an unknown parameter, a malformed "
          "ROS argument or params file included); 3 the rig missing, dead, tripped or refusing; 4 an output "
          "could not be written; 130/143 stopped by SIGINT/SIGTERM.\n"
          "Parameters on the command line: iterate --ros-args -p method:=classical -p gain:=0.5")


def help_text() -> str:
    """``iterate --help``: the parameter table from the descriptors the node declares."""
    from rig_contract.rosargs import help_text as table
    from .parameters import help_rows
    return table("iterate", SUMMARY, help_rows(), "ilc_drivefile", EPILOG)


def command_line(args: list[str], err: TextIO, out: TextIO) -> tuple[Optional[int], list[str]]:
    """The checks of the command line before rclpy: (exit status to leave with or None, params files).

    ``-h``/``--help``: the table, exit 0. Any other argument of iterate's own (outside
    ``--ros-args``), a malformed ROS argument or params file: one line, exit 2."""
    from rig_contract.rosargs import ArgumentError, check_ros_args, split_args, wants_help
    own, ros = split_args(args[1:])
    if wants_help(own):
        out.write(help_text())
        out.flush()
        return ExitCode.CONVERGED, []
    if own:
        error(err, f"unknown argument {own[0]!r}: parameters go after --ros-args (-p NAME:=VALUE); "
                   "'iterate --help' lists them")
        return ExitCode.BAD_INPUT, []
    try:
        return None, check_ros_args(ros)
    except ArgumentError as exc:
        error(err, exc)
        return ExitCode.BAD_INPUT, []


def _check_params_files(files: list[str], args: list[str], err: TextIO) -> bool:
    """Every params file has a block for this node (else one line, False); other nodes' blocks warned."""
    from rig_contract.rosargs import ArgumentError, node_name_of, params_file_blocks, split_args
    ns, name = node_name_of(split_args(args[1:])[1], "ilc_drivefile")
    try:
        for warning in params_file_blocks(files, ns, name):
            print(f"iterate: warning: {warning}", file=err, flush=True)
    except ArgumentError as exc:
        error(err, exc)
        return False
    return True


def _warm_imports() -> None:
    """Import what the report worker draws with (matplotlib, 0.5-1 s) while the rig is being found,
    so its first drawing does not take the interpreter from the campaign's first playouts."""
    try:
        from .report import figures
        figures.pyplot()
    except Exception:     # the worker imports it again and reports what fails
        pass


def _main(argv: Optional[list[str]] = None) -> int:
    from rig_contract.rosargs import init, split_args
    args = list(sys.argv if argv is None else argv)
    reopen_closed_fds()            # no run file may take descriptor 1 or 2 (C loggers write there)
    out, err = console(sys.stdout), console(sys.stderr)
    code, files = command_line(args, err, out)
    if code is not None:
        return code
    if not _check_params_files(files, args, err):
        return ExitCode.BAD_INPUT
    echo = echo_wanted(split_args(args[1:])[1])
    problem = init(args + (["--ros-args", "--disable-stdout-logs"] if echo else []),
                   signal_handler_options=SignalHandlerOptions.NO)
    if problem:
        error(err, f"ROS arguments: {problem}")
        return ExitCode.BAD_INPUT
    stop = StopRequest()
    stop.install()
    node: Optional[IlcNode] = None
    executor = None
    spin = None
    try:
        try:
            node = IlcNode(stop=stop, echo_log=echo)
        except ParameterError as exc:
            error(err, exc, EchoLogger(rclpy.logging.get_logger("ilc_drivefile"), echo=False))
            return ExitCode.BAD_INPUT
        stop.on_request(node.rig.wake)
        threading.Thread(target=_warm_imports, name="iterate-imports", daemon=True).start()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin = threading.Thread(target=executor.spin, name="iterate-spin", daemon=True)
        spin.start()
        return run_iterate(node, out, err=err, stop=stop)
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
