"""``ros2 run ilc_drivefile iterate``: develop a drive file on a rig reached over ROS 2.

Identifies the rig (white-pink noise, H1), plays the initial 10 % drive, iterates
(classical ILC or QNILC) until every channel's relative RMS error is below the tolerance
or the iteration limit, printing one line per iteration, and writes the run directory
``<output_dir>/<stamp>/`` (``latest`` points at it) with ``summary.json`` and the final drive.

Exit status: 0 converged; 1 not converged within max_iterations; 2 bad input or
parameter; 3 the rig is missing, timed out, tripped or rejected a drive.
"""
from __future__ import annotations

import sys
import threading
from pathlib import Path
from typing import Optional, TextIO

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor

from .core.campaign import CampaignError, IterationRecord, Observer, Playout, run_campaign
from .core.frf import FrfEstimate
from .core.records import InputError, TimeHistory
from .node import IlcNode, ReportPublisher
from .ros_rig import RigError
from .rundir import make_run_dir, summary_dict, write_json_atomic

EXIT_CONVERGED, EXIT_NOT_CONVERGED, EXIT_BAD_INPUT, EXIT_RIG = 0, 1, 2, 3


class Observers(Observer):
    """Fan-out of the campaign hooks to several observers."""

    def __init__(self, *observers: Observer) -> None:
        self.observers = [o for o in observers if o is not None]

    def playout_started(self, purpose, iteration, drive):
        for o in self.observers:
            o.playout_started(purpose, iteration, drive)

    def playout_done(self, playout):
        for o in self.observers:
            o.playout_done(playout)

    def identification_done(self, estimate):
        for o in self.observers:
            o.identification_done(estimate)

    def iteration_done(self, record, converged):
        for o in self.observers:
            o.iteration_done(record, converged)

    def playout_rejected(self, playout):
        for o in self.observers:
            o.playout_rejected(playout)


class ConsoleObserver(Observer):
    """One line per iteration with every channel's relative RMS error."""

    def __init__(self, channel_names: list[str], band: tuple[float, float], out: TextIO) -> None:
        self.names = channel_names
        self.band = band
        self.out = out

    def _print(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    def playout_done(self, playout: Playout) -> None:
        if playout.purpose == "identification":
            self._print(f"identification: played {playout.drive.shape[0]} samples of white-pink noise "
                        f"in {playout.seconds:.1f} s")

    def identification_done(self, estimate: FrfEstimate) -> None:
        inband = (estimate.freqs >= self.band[0]) & (estimate.freqs <= self.band[1])
        coh = estimate.coherence[inband]
        self._print(f"identification: H1 FRF {estimate.frf.shape[1]}x{estimate.frf.shape[2]}, "
                    f"{estimate.averages} averages, coherence in band min {coh.min():.3f} mean {coh.mean():.3f}")

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        errs = "  ".join(f"{n} {v:7.2f}" for n, v in zip(self.names, record.rms_error_pct))
        gain = "   -  " if not np.isfinite(record.gain) else f"{record.gain:6.3f}"
        total = sum(v for k, v in record.playouts.items() if k != "identification")
        self._print(f"k={record.iteration:3d}  gain {gain}  rms error %  {errs}   playouts {total}"
                    + ("  converged" if converged else ""))


def load_target(path: str) -> TimeHistory:
    """The target from ``path`` (RPC III or CSV), or the embedded default when empty."""
    if not path:
        from .core.targets import default_target
        return default_target()
    from .core.files import read_time_history
    return read_time_history(path)


def match_to_rig(target: TimeHistory, names: list[str], sample_rate: float, channel_map: str) -> TimeHistory:
    """Reorder the target's channels to the rig's response channels; InputError on mismatch."""
    mapping = None
    if channel_map:
        mapping = {}
        for item in channel_map.split(","):
            if "=" not in item:
                raise InputError("parameter channel_map", "channel_map", f"expected 'target=rig', got {item!r}")
            a, b = item.split("=", 1)
            mapping[a.strip()] = b.strip()
    from .core.files import check_against_rig
    return check_against_rig(target, names, sample_rate, mapping)


def run_iterate(node: IlcNode, out: TextIO = sys.stdout, extra_observers: tuple[Observer, ...] = ()) -> int:
    """The whole job on a node that an executor spins on another thread; returns the exit status."""
    s = node.settings
    cfg = s.config
    try:
        target = load_target(s.target_file)
    except InputError as exc:
        print(f"iterate: error: {exc}", file=out, flush=True)
        return EXIT_BAD_INPUT
    try:
        info = node.rig.wait_for_rig(s.rig_timeout_s)
    except RigError as exc:
        print(f"iterate: error: {exc}", file=out, flush=True)
        return EXIT_RIG
    try:
        target = match_to_rig(target, info.response_channels, info.sample_rate, s.channel_map)
    except InputError as exc:
        print(f"iterate: error: {exc}", file=out, flush=True)
        return EXIT_BAD_INPUT

    run_dir = make_run_dir(s.output_dir)
    print(f"iterate: rig {info.name!r} at {info.sample_rate:g} Hz, target {target.source} "
          f"({target.num_samples} samples x {target.num_channels}), method {cfg.method}"
          + (f" gain {cfg.gain:g}" if cfg.method == "classical" else "") + f", output {run_dir}", file=out, flush=True)
    node.publish_target(target.data, target.sample_rate, list(target.channel_names), list(target.units))
    names = list(target.channel_names)
    # the record's observers (MCAP, progress line) go first so the progress line is cleared
    # before the per-iteration lines print
    record_observers, finish_record = attach_campaign_record(node, run_dir, target, info, s, out=out)
    observers = Observers(*record_observers, ConsoleObserver(names, cfg.band, out), ReportPublisher(node, names),
                          *extra_observers)
    try:
        result = run_campaign(node.rig, target.data, cfg, observers)
    except CampaignError as exc:
        finish_record(None)
        print(f"iterate: error: {exc}", file=out, flush=True)
        return EXIT_BAD_INPUT
    except BaseException:
        finish_record(None)
        raise
    record = finish_record(result)

    outputs = write_outputs(run_dir, result, target, info, s)
    write_json_atomic(run_dir / "summary.json", summary_dict(
        result, rig=info.name, channel_names=names, target_source=target.source,
        parameters={k: v for k, v in s.raw.items()}, extra={"outputs": outputs, "drive_channels": info.drive_channels,
                                                             "drive_units": info.drive_units, **record}))
    if result.failed:
        print(f"iterate: error: campaign stopped: {result.stop_reason}; "
              f"{len(result.iterations)} completed iterations kept in {run_dir}", file=out, flush=True)
        return EXIT_RIG
    print(f"iterate: {result.stop_reason}; {result.total_playouts} playouts "
          f"(+{result.playouts['identification']} identification); outputs in {run_dir}", file=out, flush=True)
    return EXIT_CONVERGED if result.converged else EXIT_NOT_CONVERGED


def attach_campaign_record(node: IlcNode, run_dir, target: TimeHistory, info, settings, *, out=None,
                           progress: bool = True, report: bool = True):
    """Create the campaign record (``run_dir/campaign.mcap``), the layout, the console progress and the hooks.

    Returns ``(observers, finish)``: put the observers in the campaign's fan-out (the progress
    observer first); call ``finish(result)`` once the campaign is over (``None`` when it raised):
    it closes the MCAP, writes the report and returns the dict to merge into summary.json.
    ``finish`` is idempotent and never raises for the report.
    """
    from rig_contract.qos import LATCHED, STATUS_TOPIC, STREAM, STREAM_TOPIC
    from rig_msgs.msg import ForceBlock, RigStatus
    from .layout import write_layout
    from .progress import ConsoleProgress
    from .record.topics import MCAP_NAME
    from .record.writer import CampaignRecorder

    run_dir = Path(run_dir)
    out = out if out is not None else sys.stdout
    cfg = settings.config
    recorder = CampaignRecorder(
        run_dir / MCAP_NAME, campaign_id=node.campaign_id, channel_names=list(target.channel_names),
        units=list(target.units), drive_channels=list(info.drive_channels), drive_units=list(info.drive_units),
        sample_rate=info.sample_rate, target=target.data, parameters=dict(settings.raw), method=cfg.method,
        tolerance_pct=cfg.tolerance_pct, rig_name=info.name)
    write_layout(run_dir / "foxglove_layout.json", list(target.channel_names), list(info.drive_channels),
                 cfg.tolerance_pct)
    previous = node.rig.on_result

    def on_result(drive_msg, result_msg):
        if previous is not None:
            previous(drive_msg, result_msg)
        recorder.log_playout_result(drive_msg, result_msg)

    node.rig.on_result = on_result
    subs = [node.create_subscription(RigStatus, STATUS_TOPIC, recorder.log_rig_status, LATCHED)]
    observers: list[Observer] = []
    prog = None
    if progress:
        prog = ConsoleProgress(out=out)
        observers.append(prog)
        subs.append(node.create_subscription(ForceBlock, STREAM_TOPIC, prog.on_force_block, STREAM))
    observers.append(recorder)
    done: dict = {}

    def finish(result):
        if done:
            return done
        node.rig.on_result = previous
        for sub in subs:
            node.destroy_subscription(sub)
        if prog is not None:
            prog.close()
        done["mcap"] = recorder.close(result)
        done["foxglove_layout"] = "foxglove_layout.json"
        if report and result is not None:
            try:
                from .report import write_report
                done.update(write_report(run_dir, result, target.data, info.sample_rate,
                                         list(target.channel_names), list(target.units),
                                         list(info.drive_channels), list(info.drive_units)))
            except Exception as exc:  # a figure that fails must not lose the run's summary
                done["report_error"] = f"{type(exc).__name__}: {exc}"
        return done

    return observers, finish


def write_outputs(run_dir: Path, result, target: TimeHistory, info, settings) -> list[str]:
    """Final drive (and, on request, every iteration's drive) as RPC III and CSV."""
    from .core.files import write_time_history
    written: list[str] = []
    drives = []
    if result.final_drive is not None:
        drives.append(("drive_final", result.final_drive))
    if settings.save_iteration_drives:
        drives += [(f"drive_k{r.iteration:02d}", r.drive) for r in result.iterations]
    for stem, data in drives:
        th = TimeHistory(data=data, sample_rate=info.sample_rate, channel_names=tuple(info.drive_channels),
                         units=tuple(info.drive_units), source=stem)
        for ext in (".rsp", ".csv"):
            write_time_history(run_dir / f"{stem}{ext}", th)
            written.append(f"{stem}{ext}")
    return written


def main(argv: Optional[list[str]] = None) -> int:
    args = sys.argv if argv is None else argv
    rclpy.init(args=args)
    node: Optional[IlcNode] = None
    executor = None
    spin = None
    try:
        try:
            node = IlcNode()
        except (CampaignError, InputError, ValueError, TypeError) as exc:
            print(f"iterate: error: parameter {exc}", flush=True)
            return EXIT_BAD_INPUT
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin = threading.Thread(target=executor.spin, name="iterate-spin", daemon=True)
        spin.start()
        return run_iterate(node)
    except KeyboardInterrupt:
        print("iterate: interrupted", flush=True)
        return 130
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
