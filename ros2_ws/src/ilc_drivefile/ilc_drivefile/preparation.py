"""Everything ``iterate`` checks before anything is played or written, in data-flow order.

Parameters (already checked by the node) -> the output directory -> the target (read, matched
to the rig) -> a resumed campaign's checkpoint, or what a new one starts from (an initial
drive file, a reused identification) -> the campaign runner, which checks the configuration
against the rig. Any problem is an exception with one line naming the file, parameter or
path; :func:`prepare` returns what the campaign needs.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
from rig_contract.codes import STATE_CODES

from .core.campaign import CampaignRunner, CampaignState, load_state
from .core.campaign.validate import (CampaignFacts, CheckpointError, check_checkpoint, check_checkpoint_against,
                                     check_same_config)
from .core.files import check_against_rig, read_time_history
from .core.frf import FrfEstimate
from .core.frf_file import check_frf_against_rig, read_frf
from .core.records import InputError, TimeHistory
from .core.targets import default_target_for
from .parameters import PARAMETER_TABLE, IterateSettings, ParameterError, check_for_rig, settings_from_values
from .ros_rig import RigError, RigInfo, RosRig
from .record.reader import RecordError
from .rigtarget import target_for_rig
from .record.recover import check_continuable
from .rundir import CHECKPOINT, FRF_FILE, MCAP, check_output_dir
from .runlock import LockError, RunLock, RunLocked

#: parameters a resumed campaign may change (how to reach the rig), the rest come from the checkpoint
OPERATIONAL = ("rig_timeout_s", "response_timeout_s", "rig_namespace", "rig_name", "resume", "output_dir",
               "continue_on_rig", "report_every_iteration")
#: what names a rig: a resumed campaign continues only on the rig it ran on (unless continue_on_rig)
IDENTITY = ("name", "model", "kernel")


@dataclass
class Prepared:
    """What the campaign needs once every check has passed."""

    settings: IterateSettings         # effective settings (a resumed run's come from its checkpoint)
    target: TimeHistory               # matched to the rig's response channels
    info: RigInfo
    runner: CampaignRunner
    resume_dir: Optional[Path] = None  # the run directory continued, or None for a new run
    target_sha256: str = ""
    campaign_id: str = ""              # a resumed campaign keeps its id
    lock: Optional[RunLock] = None     # this process's lock of resume_dir
    continued_from: str = ""           # the run a campaign on another rig continues (continue_on_rig)
    preparation: Optional[dict[str, Any]] = None   # what was done to the target (:mod:`.rigtarget`)
    set_member: Optional[dict[str, Any]] = None    # in a drive set: the set, this target's name and place
    resume_as: str = ""                # what resume:= continues this campaign ("": its run directory)


#: the longest target accepted, as float64 bytes: a campaign holds a few records of its length
#: (target, drive, response, their spectra) besides the impedance, so 2 GiB of memory allows this
MAX_TARGET_BYTES = 256 * 2**20


def load_target(settings: IterateSettings, response_channels: Sequence[str] = ()) -> TimeHistory:
    """The target file of the settings (RPC III or CSV), or, when empty, the embedded default
    for a rig with these response channels (the full-vehicle target for the full vehicle)."""
    if not settings.target_file:
        return default_target_for(response_channels)
    return read_time_history(settings.target_file, settings.sample_rate or None, max_bytes=MAX_TARGET_BYTES)


def target_digest(target: TimeHistory) -> str:
    """sha256 of the target's samples and channel names: a resumed run must have the same target."""
    h = hashlib.sha256(np.ascontiguousarray(target.data, dtype="<f8").tobytes())
    h.update("\0".join(target.channel_names).encode("utf-8"))
    return h.hexdigest()


def resolve_run(resume: str, output_dir: str) -> Path:
    """The run directory ``resume`` names: ``latest``, a path, or a name under ``output_dir``."""
    candidates = [Path(output_dir) / "latest"] if resume == "latest" else [Path(resume), Path(output_dir) / resume]
    for c in candidates:
        if (c / CHECKPOINT).is_file():
            return c.resolve()
    raise ParameterError("resume", f"{candidates[0]}: no {CHECKPOINT} there (not a run directory of iterate, "
                         "or one that stopped before its first playout)")


def resumed_settings(given: IterateSettings, saved: dict[str, Any]) -> IterateSettings:
    """The checkpoint's parameters, with the operational ones given now; a campaign parameter given
    now with another value than the checkpoint's is refused."""
    merged = dict(saved)
    for name, value in given.values.items():
        if name in OPERATIONAL:
            merged[name] = value
        elif value != PARAMETER_TABLE[name].default and value != saved.get(name, PARAMETER_TABLE[name].default):
            raise ParameterError(name, f"{value!r} differs from the resumed campaign's {saved.get(name)!r} "
                                 "(a resumed campaign keeps its parameters)")
    return settings_from_values({k: v for k, v in merged.items() if k in PARAMETER_TABLE})


def load_initial_drive(path: str, info: RigInfo) -> np.ndarray:
    """A drive file for the rig's drive channels (by name) at its sample rate."""
    drive = read_time_history(path)
    matched = check_against_rig(drive, info.drive_channels, info.sample_rate)
    return matched.data


def load_estimate(source: str, info: RigInfo) -> FrfEstimate:
    """A reused identification: a run directory's frf.npz, or an FRF file; checked against the rig."""
    p = Path(source)
    path = p / FRF_FILE if p.is_dir() else p
    f = read_frf(path)
    check_frf_against_rig(f, str(path), info.drive_channels, info.response_channels, info.sample_rate)
    return f.estimate


def check_rig_ready(rig: RosRig) -> None:
    """RigError if the rig's status says it is tripped or faulted (it would refuse every drive)."""
    st = rig.status
    if st is not None and st.state in (STATE_CODES["tripped"], STATE_CODES["fault"]):
        what = "tripped" if st.state == STATE_CODES["tripped"] else "in fault"
        raise RigError(f"rig {st.rig_name!r} is {what}" + (f" on {st.channel}" if st.channel else "")
                       + (f": {st.reason}" if st.reason else "") + "; reset it (rig/reset) before a campaign")


def rig_identity(info: RigInfo) -> dict[str, str]:
    """What names the rig in a checkpoint: its name, model and kernel (as its status says)."""
    return {"name": info.name, "model": info.model, "kernel": info.kernel}


def _check_same_channels(extra: dict[str, Any], info: RigInfo, where: Path) -> None:
    rig = extra.get("rig", {})
    for key, now in (("drive_channels", info.drive_channels), ("response_channels", info.response_channels),
                     ("sample_rate", info.sample_rate)):
        if key in rig and rig[key] != now:
            raise InputError(str(where / CHECKPOINT), "rig", f"the campaign ran on a rig with {key} {rig[key]!r}, "
                             f"this rig has {now!r}")


def checkpoint_rig_differs(extra: dict[str, Any], info: RigInfo) -> str:
    """How the rig differs from the one the checkpoint's campaign ran on ("" = the same rig): every
    identity field both name (a status without a model or kernel, e.g. an older bridge's, is not compared)."""
    was, now = extra.get("rig", {}), rig_identity(info)
    diff = [f"{k} {was[k]!r}, this rig {now[k]!r}" for k in IDENTITY if was.get(k) and now[k] and was[k] != now[k]]
    return "; ".join(diff)


def _lock(run: Path) -> RunLock:
    try:
        return RunLock.acquire(run)
    except RunLocked as exc:
        raise ParameterError("resume", str(exc)) from None
    except LockError as exc:
        raise InputError(str(exc.path), "lock", exc.reason) from None


def _check_run_files(run: Path) -> None:
    """Nothing a resumed campaign writes in place may be a symbolic link, and its record must be
    one that can be continued."""
    for name in (MCAP, CHECKPOINT):
        p = run / name
        if p.is_symlink():
            raise InputError(str(p), "file", f"is a symbolic link (to {os.readlink(p)}); a run directory's "
                             "record and checkpoint must be its own files, never written through a link")
    try:
        check_continuable(run / MCAP)
    except RecordError as exc:
        raise InputError(str(run / MCAP), "record", str(exc).split(": ", 1)[-1]) from None


def _load_checkpoint(run: Path, given: IterateSettings) -> tuple[CampaignState, dict[str, Any], IterateSettings]:
    """The checkpoint of ``run`` checked with itself and its parameters, and the resumed settings."""
    path = run / CHECKPOINT
    try:
        state, config, extra = load_state(path)
        check_checkpoint(state, config, extra)
        settings = resumed_settings(given, extra.get("parameters", {}))
        check_same_config(config, settings.config)
    except CheckpointError as exc:
        raise InputError(str(path), f"checkpoint: {exc.field}", exc.problem) from None
    except ValueError as exc:
        if isinstance(exc, (InputError, ParameterError)):
            raise
        raise InputError(str(path), "checkpoint", str(exc).split(": ", 1)[-1]) from None
    return state, extra, settings


def _check_resumed(state: CampaignState, extra: dict[str, Any], settings: IterateSettings, target: TimeHistory,
                   info: RigInfo, run: Path, digest: str) -> None:
    """The checkpoint against the target and the rig of the campaign that continues it."""
    _check_same_channels(extra, info, run)
    if extra.get("target_sha256") not in (None, digest):
        raise InputError(target.source, "target", f"differs from the target of the resumed campaign in {run}")
    facts = CampaignFacts(target_samples=target.num_samples, response_channels=len(info.response_channels),
                          drive_channels=len(info.drive_channels), sample_rate=info.sample_rate,
                          lead_s=settings.config.scales(info.sample_rate).lead_s)
    try:
        check_checkpoint_against(state, settings.config, facts)
    except CheckpointError as exc:
        raise InputError(str(run / CHECKPOINT), f"checkpoint: {exc.field}", exc.problem) from None


@dataclass
class _Resume:
    """A resumed campaign's run directory, lock, checkpoint and stored metadata."""

    run: Path
    lock: RunLock
    state: Optional[CampaignState]
    extra: dict[str, Any]


def _open_resume(settings: IterateSettings) -> tuple[_Resume, IterateSettings]:
    run = resolve_run(settings.resume, settings.output_dir)
    lock = _lock(run)
    try:
        _check_run_files(run)
        state, extra, settings = _load_checkpoint(run, settings)
    except BaseException:
        lock.release()
        raise
    return _Resume(run, lock, state, extra), settings


def prepare(rig: RosRig, settings: IterateSettings, stop: Any = None) -> Prepared:
    """Run every check; raises OutputError, InputError, ParameterError, CampaignError or RigError."""
    check_output_dir(settings.output_dir)
    resume: Optional[_Resume] = None
    if settings.resume:
        resume, settings = _open_resume(settings)
    try:
        return _prepare(rig, settings, resume, stop)
    except BaseException:
        if resume is not None:
            resume.lock.release()
        raise


def _prepare(rig: RosRig, settings: IterateSettings, resume: Optional[_Resume], stop: Any) -> Prepared:
    target = load_target(settings) if settings.target_file else None   # a bad file fails before the rig is waited for
    info = rig.wait_for_rig(settings.rig_timeout_s)
    check_rig_ready(rig)
    if target is None:
        target = load_target(settings, info.response_channels)
    check_for_rig(settings, info.sample_rate)
    target, preparation = target_for_rig(target, info, settings)
    digest = target_digest(target)
    initial = load_initial_drive(settings.initial_drive_file, info) if settings.initial_drive_file else None
    continued_from = ""
    if resume is not None:
        assert resume.state is not None
        _check_resumed(resume.state, resume.extra, settings, target, info, resume.run, digest)
        differs = checkpoint_rig_differs(resume.extra, info)
        if differs and not settings.continue_on_rig:
            raise InputError(str(resume.run / CHECKPOINT), "rig", f"the campaign ran on another rig ({differs}); "
                             "continue_on_rig:=true continues it on this one (identified again)")
        if differs:   # a new campaign on this rig, from the last accepted drive, in a new run directory
            initial = resume.state.drive if resume.state.history else None
            settings = _beside(settings, resume.run)
            continued_from, resume = str(resume.run), _released(resume)
    reuse = settings.frf_from and resume is None and not continued_from    # another rig is identified again
    estimate = load_estimate(settings.frf_from, info) if reuse else None
    runner = CampaignRunner(rig, target.data, settings.config, estimate=estimate,
                            state=resume.state if resume is not None else None, stop=stop, initial_drive=initial)
    return Prepared(settings=settings, target=target, info=info, runner=runner,
                    resume_dir=resume.run if resume is not None else None, target_sha256=digest,
                    campaign_id=str(resume.extra.get("campaign_id", "")) if resume is not None else "",
                    lock=resume.lock if resume is not None else None, continued_from=continued_from,
                    preparation=preparation)


def _beside(settings: IterateSettings, run: Path) -> IterateSettings:
    """The settings of a campaign continued on another rig: its run directory goes beside the old one
    unless ``output_dir`` says where."""
    if settings.output_dir != PARAMETER_TABLE["output_dir"].default:
        return settings
    where = str(run.parent)
    check_output_dir(where)
    return replace(settings, output_dir=where, values={**settings.values, "output_dir": where})


def _released(resume: _Resume) -> None:
    """Give up a resumed run directory (its campaign continues in a new one)."""
    resume.lock.release()
