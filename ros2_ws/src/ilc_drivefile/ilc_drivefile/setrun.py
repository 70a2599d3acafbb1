"""A drive set run by ``iterate``: every target of a schedule iterated to its sign-off in turn, on
one identification of the rig, in one run directory.

::

    <output_dir>/<stamp>/            the set (``latest`` points at it)
        set.json                     the set's parameters, schedule and targets (written first)
        frf.npz                      the set's identification (the first target plays it; or frf_from:=)
        foxglove_layout.json         one layout for every target's record
        01_<name>/ ... NN_<name>/    a folder per target: the run directory of its campaign
        summary.json                 the set's summary, written last (after every target)

The checks come first (:mod:`.setplan`); each target's campaign is then the one campaign of
``iterate`` (``run_one``, :func:`.iterate._run_in`) in its folder, with the set's estimate
(``estimate=``, nothing inside the campaign changes) and its own tolerance and sign-off bands.
A target that ends converged or at its iteration limit is followed by the next; a failed or
stopped one ends the set (its exit status), and ``resume:=`` continues it there: finished targets
are kept, the one in progress continues from its checkpoint, the rest start.
"""
from __future__ import annotations

import json
import os
from typing import Any, Callable, Optional, TextIO

from .core.atomic import OutputError
from .core.campaign import CampaignError, CampaignRunner, Observer
from .core.driveset import SET_FILE, set_summary, target_row
from .core.frf import FrfEstimate
from .core.frf_file import FrfFile, encode_frf
from .core.records import InputError
from .layout import foxglove_layout
from .parameters import ParameterError
from .preparation import Prepared, load_estimate, load_target, target_digest
from .rig_info import RigError
from .rigtarget import identification_s, target_for_rig
from .rundir import FRF_FILE, LAYOUT, MCAP, SUMMARY, RunDirectory
from .runlock import RunLock
from .setplan import PlannedTarget, SetPlan, manifest, plan_set

RunOne = Callable[..., int]


def _error(err: TextIO, message: Any, log: Any = None) -> None:
    print(f"iterate: error: {message}", file=err, flush=True)
    if log is not None:
        log.record_error(f"iterate: error: {message}")


def _say(node: Any, out: TextIO, line: str) -> None:
    print(line, file=out, flush=True)
    node.get_logger().record(line)


class SetIdentification(Observer):
    """The first target's identification written as the set's ``frf.npz`` (every later target reuses it)."""

    def __init__(self, set_run: RunDirectory, info: Any) -> None:
        self.set_run, self.info = set_run, info

    def identification_done(self, estimate: FrfEstimate) -> None:
        f = FrfFile(estimate, self.info.sample_rate, tuple(self.info.drive_channels),
                    tuple(self.info.response_channels))
        self.set_run.write_bytes(FRF_FILE, encode_frf(f))


def checked_plan(node: Any, err: TextIO) -> tuple[int, Optional[SetPlan]]:
    """:func:`.setplan.plan_set` with its exceptions turned into one line and an exit status."""
    log = node.get_logger()
    try:
        return 0, plan_set(node.rig, node.settings)
    except OutputError as exc:
        _error(err, f"output_dir: {exc}", log)
        return 4, None
    except (InputError, ParameterError, CampaignError) as exc:
        _error(err, exc, log)
        return 2, None
    except RigError as exc:
        _error(err, exc, log)
        return 3, None


def open_set(plan: SetPlan) -> RunDirectory:
    """The set's run directory: made (with set.json and the layout), or the resumed one reopened."""
    if plan.resume_dir is not None:
        run = RunDirectory.reopen(plan.resume_dir, plan.lock)
        plan.lock = None                     # the run directory owns it now
        return run
    run = RunDirectory.create(plan.settings.output_dir)
    try:
        if not plan.campaign_id:
            plan.campaign_id = run.path.name
        run.write_json(SET_FILE, manifest(plan))
        run.write_json(LAYOUT, foxglove_layout(list(plan.info.response_channels), list(plan.info.drive_channels),
                                               plan.settings.config.tolerance_pct))
    except BaseException:
        run.release()
        raise
    return run


def _target_dir(set_run: RunDirectory, pt: PlannedTarget) -> RunDirectory:
    """A new target's folder, locked; a record an interrupted start left (no playout completed, or
    there would be a checkpoint) is kept beside as ``campaign.mcap.interrupted``."""
    folder = set_run.path / pt.target.folder(pt.index)
    try:
        folder.mkdir(exist_ok=True)
        lock = RunLock.acquire(folder)
        if (folder / MCAP).exists():
            os.replace(folder / MCAP, folder / f"{MCAP}.interrupted")
    except OSError as exc:
        raise OutputError(folder, exc.strerror or str(exc), exc.errno) from None
    if pt.target.folder(pt.index) not in set_run.outputs:
        set_run.outputs.append(pt.target.folder(pt.index))
    return RunDirectory(folder, lock)


def prepared_target(plan: SetPlan, pt: PlannedTarget, set_run: RunDirectory, rig: Any,
                    stop: Any) -> tuple[Prepared, RunDirectory]:
    """One target's campaign as iterate runs it: its folder, its prepared target (made again and
    checked to be the one the checks saw), its runner on the set's identification."""
    info, s = plan.info, pt.settings
    member = {"set": str(set_run.path), "name": pt.target.name, "index": pt.index, "of": len(plan.targets)}
    if pt.status == "resume":
        assert pt.prepared is not None and pt.state is not None
        run = RunDirectory.reopen(set_run.path / pt.target.folder(pt.index), pt.lock)
        pt.lock = None
        runner = CampaignRunner(rig, pt.prepared.data, s.config, state=pt.state, stop=stop)
        return Prepared(settings=s, target=pt.prepared, info=info, runner=runner, resume_dir=run.path,
                        target_sha256=pt.digest, campaign_id=str(pt.extra.get("campaign_id", "")),
                        preparation=pt.preparation, set_member=member, resume_as=str(set_run.path)), run
    target, prep = target_for_rig(load_target(s), info, s)
    if target_digest(target) != pt.digest:
        raise InputError(target.source, "target", "changed since the set was checked")
    runner = CampaignRunner(rig, target.data, s.config, estimate=plan.estimate, stop=stop)
    run = _target_dir(set_run, pt)
    try:
        run.write_json(LAYOUT, foxglove_layout(list(target.channel_names), list(info.drive_channels),
                                               s.config.tolerance_pct))
    except BaseException:
        run.release()
        raise
    return Prepared(settings=s, target=target, info=info, runner=runner, target_sha256=pt.digest,
                    campaign_id=f"{plan.campaign_id}-{pt.target.name}", preparation=prep, set_member=member,
                    resume_as=str(set_run.path)), run


def _target_summary(set_run: RunDirectory, pt: PlannedTarget) -> Optional[dict[str, Any]]:
    try:
        value = json.loads((set_run.path / pt.target.folder(pt.index) / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def write_set_summary(set_run: RunDirectory, plan: SetPlan, stop_reason: str) -> dict[str, Any]:
    """The set's summary.json from every target's own summary (written last)."""
    fs = plan.info.sample_rate
    ident_s = identification_s(plan.settings.config, fs)
    rows = []
    for pt in plan.targets:
        oob = pt.preparation.get("out_of_band", {})
        record_s = (int(pt.preparation.get("samples", 0)) + 2 * int(oob.get("lead_samples", 0))) / fs
        rows.append(target_row(pt.target, pt.index, _target_summary(set_run, pt), record_s, ident_s))
    payload = set_summary(rows, schedule=plan.drive_set.source, rig=plan.info.name,
                          parameters=dict(plan.settings.values), stop_reason=stop_reason)
    for pt in plan.targets:
        name = pt.target.folder(pt.index)
        if (set_run.path / name).is_dir() and name not in set_run.outputs:
            set_run.outputs.append(name)
    set_run.write_summary({**payload, "campaign_id": plan.campaign_id, "sample_rate": fs,
                           "channel_names": list(plan.info.response_channels)})
    return payload


def _final_line(payload: dict[str, Any], set_run: RunDirectory) -> str:
    t = payload["totals"]
    return (f"iterate: drive set: {t['converged']} of {t['targets']} targets converged; {t['playouts']} playouts "
            f"(+{t['identification']} identification), rig time {t['rig_time_s'] / 60.0:.1f} min; "
            f"outputs in {set_run.path}")


def run_set(node: Any, out: TextIO, err: TextIO, stop: Any, run_one: RunOne,
            extra_observers: tuple[Observer, ...] = ()) -> int:
    """The whole drive set on a node an executor spins elsewhere; returns the exit status."""
    status, plan = checked_plan(node, err)
    if plan is None:
        return status
    try:
        set_run = open_set(plan)
    except OutputError as exc:
        plan.release()
        _error(err, exc, node.get_logger())
        return 4
    try:
        return _run_targets(node, set_run, plan, out, err, stop, run_one, extra_observers)
    finally:
        plan.release()
        set_run.release()


def _run_targets(node: Any, set_run: RunDirectory, plan: SetPlan, out: TextIO, err: TextIO, stop: Any,
                 run_one: RunOne, extra_observers: tuple[Observer, ...]) -> int:
    n = len(plan.targets)
    for pt in plan.targets:
        head = f"drive set: target {pt.index}/{n} {pt.target.name}"
        if pt.status == "done":
            s = pt.summary or {}
            _say(node, out, f"{head}: kept ({s.get('stop_reason')}; {(s.get('playouts') or {}).get('total')} playouts)")
            continue
        reason = stop() if stop is not None else None
        if reason:                      # stopped between two targets: nothing of the next one is made
            _error(err, f"drive set stopped before target {pt.index} ({pt.target.name}): {reason}; resume:="
                        f"{set_run.path}", node.get_logger())
            _finish(set_run, plan, f"stopped before target {pt.index} ({pt.target.name}): {reason}", err, node)
            return stop.exit_code() if hasattr(stop, "exit_code") else 130
        _say(node, out, f"{head} ({pt.target.file})" + (", resumed" if pt.status == "resume" else ""))
        identifies = plan.estimate is None and pt.status == "new"
        try:
            p, run = prepared_target(plan, pt, set_run, node.rig, stop)
        except (InputError, CampaignError) as exc:
            _error(err, exc, node.get_logger())
            write_set_summary(set_run, plan, f"target {pt.index} ({pt.target.name}): {exc}")
            return 2
        except OutputError as exc:
            _error(err, exc, node.get_logger())
            return 4
        node.rig.drive_label = pt.target.name
        try:
            code = run_one(node, run, p, out, extra_observers + ((SetIdentification(set_run, plan.info),)
                                                                 if identifies else ()), err, stop)
        finally:
            run.release()
            node.rig.drive_label = ""
        if code not in (0, 1):
            _finish(set_run, plan, f"target {pt.index} ({pt.target.name}) ended the set (exit status {code})", err,
                    node)
            return code
        if plan.estimate is None:
            try:
                plan.estimate = load_estimate(str(set_run.path / FRF_FILE), plan.info)
            except InputError as exc:
                _error(err, exc, node.get_logger())
                _finish(set_run, plan, f"the set's identification could not be read: {exc}", err, node)
                return 2
    payload = _finish(set_run, plan, "", err, node)
    if payload is None:
        return 4
    _say(node, out, _final_line(payload, set_run))
    return 0 if payload["converged"] else 1


def _finish(set_run: RunDirectory, plan: SetPlan, reason: str, err: TextIO, node: Any) -> Optional[dict[str, Any]]:
    """The set's summary (its stop reason: ``reason``, or how many targets converged); None if it
    could not be written (said in one line)."""
    try:
        return write_set_summary(set_run, plan, reason)
    except OutputError as exc:
        _error(err, f"{exc}; the drive set in {set_run.path} has no summary.json", node.get_logger())
        return None
