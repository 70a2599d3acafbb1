"""Everything a drive set checks before anything is played or written, in data-flow order.

The set's parameters (a resumed set's come from its ``set.json``) -> the output directory -> the
schedule (:mod:`.core.driveset`) -> the rig -> every target read, matched, prepared and checked
against its tolerance (:mod:`.rigtarget`) -> in a resumed set, what each target's folder holds:
a finished campaign (kept), a checkpoint (continued, checked as a single run's is), or nothing
(started) -> the identification the set reuses (``frf_from:=``, or the set's ``frf.npz``). Any
problem is an exception with one line; :func:`plan_set` returns the :class:`SetPlan`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from .core.campaign import CampaignState
from .core.driveset import SET_FILE, DriveSet, SetTarget, read_schedule
from .core.frf import FrfEstimate
from .core.records import InputError, TimeHistory
from .parameters import IterateSettings, ParameterError, check_for_rig, settings_from_values
from .preparation import (_check_resumed, _check_run_files, _load_checkpoint, _lock, check_rig_ready,
                          checkpoint_rig_differs, load_estimate, load_target, resumed_settings, rig_identity,
                          target_digest)
from .rig_info import RigInfo
from .rigtarget import target_for_rig
from .rundir import CHECKPOINT, FRF_FILE, LATEST, SUMMARY, check_output_dir
from .runlock import RunLock
from .summary import plain

#: the parameters of a set's target that come from its schedule entry, not from the set
TARGET_VALUES = ("target_file", "drive_set", "resume")


@dataclass
class PlannedTarget:
    """One target of the set as checked: its settings, its prepared target's digest and report, and
    what its folder holds (``new``, ``resume``: a checkpoint to continue, ``done``: kept)."""

    target: SetTarget
    index: int
    settings: IterateSettings
    digest: str
    preparation: dict[str, Any]
    status: str = "new"
    summary: Optional[dict[str, Any]] = None          # done: its summary.json
    state: Optional[CampaignState] = None             # resume: its checkpoint
    extra: dict[str, Any] = field(default_factory=dict)
    prepared: Optional[TimeHistory] = None            # resume: the target its checkpoint was checked against
    lock: Optional[RunLock] = None                    # resume: its folder's lock


@dataclass
class SetPlan:
    """What a drive set needs once every check has passed."""

    settings: IterateSettings
    drive_set: DriveSet
    info: RigInfo
    targets: list[PlannedTarget]
    resume_dir: Optional[Path] = None
    lock: Optional[RunLock] = None
    campaign_id: str = ""
    estimate: Optional[FrfEstimate] = None            # the identification every target after the first reuses

    def release(self) -> None:
        """Give up every lock the checks took (the process's end does it too)."""
        for t in self.targets:
            if t.lock is not None:
                t.lock.release()
                t.lock = None
        if self.lock is not None:
            self.lock.release()
            self.lock = None


def _candidates(resume: str, output_dir: str) -> list[Path]:
    return [Path(output_dir) / LATEST] if resume == "latest" else [Path(resume), Path(output_dir) / resume]


def set_dir_of(resume: str, output_dir: str) -> Optional[Path]:
    """The drive set's run directory ``resume`` names, or the set a target folder it names belongs to."""
    for c in _candidates(resume, output_dir):
        if (c / SET_FILE).is_file():
            return c.resolve()
        if (c.parent / SET_FILE).is_file() and (c / CHECKPOINT).exists():
            return c.resolve()
    return None


def wants_set(settings: IterateSettings) -> bool:
    """Whether iterate runs a drive set: ``drive_set`` given, or ``resume`` naming a set (or one of its targets)."""
    if settings.values.get("drive_set", "").strip():
        return True
    return bool(settings.resume) and set_dir_of(settings.resume, settings.output_dir) is not None


def target_settings(settings: IterateSettings, t: SetTarget, source: str) -> IterateSettings:
    """The settings of one target's campaign: the set's, with the target's file and its schedule's
    tolerance and sign-off bands."""
    values = {**settings.values, **t.overrides, "target_file": t.file, "drive_set": "", "resume": ""}
    try:
        return settings_from_values(values)
    except ParameterError as exc:
        raise InputError(source, f"target {t.name}: {exc.name}", exc.reason) from None


def read_manifest(run: Path) -> dict[str, Any]:
    """A set's ``set.json``: its parameters, schedule and targets as it started."""
    path = run / SET_FILE
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(value, dict) or value.get("kind") != "drive_set" or not isinstance(value.get("targets"), list):
            raise ValueError("not the set.json of a drive set")
        targets = tuple(SetTarget(name=str(t["name"]), file=str(t["file"]), overrides=dict(t.get("overrides") or {}),
                                  order=t.get("order")) for t in value["targets"])
    except OSError as exc:
        raise InputError(str(path), "set", f"cannot read it: {exc.strerror or exc}") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(str(path), "set", str(exc)) from None
    value["drive_set"] = DriveSet(source=str(value.get("schedule", "")), targets=targets)
    return value


def manifest(plan: "SetPlan") -> dict[str, Any]:
    """What ``set.json`` holds (written when the set's directory is made)."""
    info = plan.info
    return plain({"kind": "drive_set", "format": 1, "campaign_id": plan.campaign_id,
                  "schedule": plan.drive_set.source, "parameters": plan.settings.values,
                  "rig": {**rig_identity(info), "drive_channels": info.drive_channels,
                          "response_channels": info.response_channels, "sample_rate": info.sample_rate},
                  "targets": [{"index": t.index, "folder": t.target.folder(t.index), "target_sha256": t.digest,
                               **t.target.as_dict()} for t in plan.targets]})


def finished_summary(folder: Path) -> Optional[dict[str, Any]]:
    """A target's summary.json when its campaign finished (converged or at its iteration limit) and has
    not gone on since; None otherwise (not started, stopped, failed, or resumed after it was written)."""
    try:
        s = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
        ckpt = folder / CHECKPOINT
        if ckpt.exists() and ckpt.stat().st_mtime_ns > (folder / SUMMARY).stat().st_mtime_ns:
            return None
    except (OSError, ValueError):
        return None
    return s if isinstance(s, dict) and s.get("failure") is None else None


def _plan_target(t: SetTarget, index: int, settings: IterateSettings, info: RigInfo, source: str,
                 set_dir: Optional[Path], saved: Optional[dict[str, Any]]) -> PlannedTarget:
    ts = target_settings(settings, t, source)
    target, prep = target_for_rig(load_target(ts), info, ts)
    digest = target_digest(target)
    pt = PlannedTarget(target=t, index=index, settings=ts, digest=digest, preparation=prep)
    if set_dir is None:
        return pt
    if saved is not None and saved.get("target_sha256") not in (None, digest):
        raise InputError(t.file, "target", f"differs from the target {t.name!r} the drive set in {set_dir} ran with")
    folder = set_dir / t.folder(index)
    pt.summary = finished_summary(folder)
    if pt.summary is not None:
        pt.status = "done"
    elif (folder / CHECKPOINT).is_file():
        _resume_target(pt, folder, target, info)
    return pt


def _resume_target(pt: PlannedTarget, folder: Path, target: TimeHistory, info: RigInfo) -> None:
    """The target's checkpoint checked with itself, its parameters, the target and the rig (its folder locked)."""
    pt.lock = _lock(folder)
    _check_run_files(folder)
    state, extra, settings = _load_checkpoint(folder, pt.settings)
    _check_resumed(state, extra, settings, target, info, folder, pt.digest)
    differs = checkpoint_rig_differs(extra, info)
    if differs:
        raise InputError(str(folder / CHECKPOINT), "rig", f"the drive set ran on another rig ({differs}); a set "
                         "continues on its own rig only")
    pt.status, pt.state, pt.extra, pt.settings, pt.prepared = "resume", state, extra, settings, target


def _open_set(settings: IterateSettings) -> tuple[Path, RunLock, dict[str, Any], IterateSettings]:
    run = set_dir_of(settings.resume, settings.output_dir)
    if run is None:
        raise ParameterError("resume", f"{_candidates(settings.resume, settings.output_dir)[0]}: not a drive set")
    if not (run / SET_FILE).is_file():
        raise ParameterError("resume", f"{run} is a target of the drive set in {run.parent}: resume the set "
                             f"(resume:={run.parent})")
    lock = _lock(run)
    try:
        saved = read_manifest(run)
        if settings.continue_on_rig:
            raise ParameterError("continue_on_rig", "a drive set continues on its own rig only")
        settings = resumed_settings(settings, saved.get("parameters", {}))
    except BaseException:
        lock.release()
        raise
    return run, lock, saved, settings


def plan_set(rig: Any, settings: IterateSettings) -> SetPlan:
    """Run every check of a drive set; raises OutputError, InputError, ParameterError, CampaignError or RigError."""
    check_output_dir(settings.output_dir)
    set_dir, lock, saved = None, None, None
    if settings.resume:
        set_dir, lock, saved, settings = _open_set(settings)
    plan: Optional[SetPlan] = None
    try:
        drive_set = saved["drive_set"] if saved is not None else read_schedule(settings.values["drive_set"])
        info = rig.wait_for_rig(settings.rig_timeout_s)
        check_rig_ready(rig)
        check_for_rig(settings, info.sample_rate)
        if saved is not None:
            _check_same_rig(saved, info, set_dir)
        plan = SetPlan(settings=settings, drive_set=drive_set, info=info, targets=[], resume_dir=set_dir, lock=lock,
                       campaign_id=str((saved or {}).get("campaign_id", "")))
        entries = (saved or {}).get("targets") or [None] * len(drive_set.targets)
        for i, (t, entry) in enumerate(zip(drive_set.targets, entries), 1):
            plan.targets.append(_plan_target(t, i, settings, info, drive_set.source, set_dir, entry))
        plan.estimate = _reused_estimate(settings, info, set_dir, plan)
    except BaseException:
        if plan is not None:
            plan.release()
        elif lock is not None:
            lock.release()
        raise
    return plan


def _check_same_rig(saved: dict[str, Any], info: RigInfo, set_dir: Optional[Path]) -> None:
    was = saved.get("rig") or {}
    now = {**rig_identity(info), "drive_channels": info.drive_channels, "response_channels": info.response_channels,
           "sample_rate": info.sample_rate}
    diff = [f"{k} {was[k]!r}, this rig {now[k]!r}" for k in now if was.get(k) and now[k] and was[k] != now[k]]
    if diff:
        raise InputError(str(Path(str(set_dir)) / SET_FILE), "rig", f"the drive set ran on another rig ({'; '.join(diff)}); "
                         "a set continues on its own rig only")


def _reused_estimate(settings: IterateSettings, info: RigInfo, set_dir: Optional[Path],
                     plan: SetPlan) -> Optional[FrfEstimate]:
    """``frf_from:=``'s identification, or a resumed set's own (its frf.npz, needed once a target has
    got past the identification)."""
    if settings.frf_from:
        return load_estimate(settings.frf_from, info)
    if set_dir is None:
        return None
    if (set_dir / FRF_FILE).is_file():
        return load_estimate(str(set_dir / FRF_FILE), info)
    if any(t.status != "new" for t in plan.targets):
        raise InputError(str(set_dir / FRF_FILE), "set", "missing: a target got past the set's identification, "
                         "whose file is gone; start the set again")
    return None
