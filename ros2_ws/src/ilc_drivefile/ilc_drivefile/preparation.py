"""Everything ``iterate`` checks before anything is played or written, in data-flow order.

Parameters (already checked by the node) -> the output directory -> the target (read, matched
to the rig) -> a resumed campaign's checkpoint, or what a new one starts from (an initial
drive file, a reused identification) -> the campaign runner, which checks the configuration
against the rig. Any problem is an exception with one line naming the file, parameter or
path; :func:`prepare` returns what the campaign needs.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
from rig_contract.codes import STATE_CODES

from .core.campaign import CampaignRunner, CampaignState, load_state
from .core.files import check_against_rig, read_time_history
from .core.frf import FrfEstimate
from .core.frf_file import check_frf_against_rig, read_frf
from .core.records import InputError, TimeHistory
from .core.targets import default_target_for
from .parameters import PARAMETER_TABLE, IterateSettings, ParameterError, check_for_rig, settings_from_values
from .ros_rig import RigError, RigInfo, RosRig
from .rundir import CHECKPOINT, FRF_FILE, check_output_dir

#: parameters a resumed campaign may change (how to reach the rig), the rest come from the checkpoint
OPERATIONAL = ("rig_timeout_s", "response_timeout_s", "rig_namespace", "rig_name", "resume", "output_dir")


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


def _check_same_rig(extra: dict[str, Any], info: RigInfo, where: Path) -> None:
    rig = extra.get("rig", {})
    for key, now in (("drive_channels", info.drive_channels), ("response_channels", info.response_channels),
                     ("sample_rate", info.sample_rate)):
        if key in rig and rig[key] != now:
            raise InputError(str(where / CHECKPOINT), "rig", f"the campaign ran on a rig with {key} {rig[key]!r}, "
                             f"this rig has {now!r}")


def prepare(rig: RosRig, settings: IterateSettings, stop: Any = None) -> Prepared:
    """Run every check; raises OutputError, InputError, ParameterError, CampaignError or RigError."""
    check_output_dir(settings.output_dir)
    resume_dir: Optional[Path] = None
    state: Optional[CampaignState] = None
    extra: dict[str, Any] = {}
    if settings.resume:
        resume_dir = resolve_run(settings.resume, settings.output_dir)
        try:
            state, _, extra = load_state(resume_dir / CHECKPOINT)
        except ValueError as exc:
            raise InputError(str(resume_dir / CHECKPOINT), "checkpoint", str(exc).split(": ", 1)[-1]) from None
        settings = resumed_settings(settings, extra.get("parameters", {}))
    target = load_target(settings) if settings.target_file else None   # a bad file fails before the rig is waited for
    info = rig.wait_for_rig(settings.rig_timeout_s)
    check_rig_ready(rig)
    if target is None:
        target = load_target(settings, info.response_channels)
    target = check_against_rig(target, info.response_channels, info.sample_rate, settings.channel_mapping())
    check_for_rig(settings, info.sample_rate)
    digest = target_digest(target)
    if resume_dir is not None:
        _check_same_rig(extra, info, resume_dir)
        if extra.get("target_sha256") not in (None, digest):
            raise InputError(target.source, "target", f"differs from the target of the resumed campaign in {resume_dir}")
    initial = load_initial_drive(settings.initial_drive_file, info) if settings.initial_drive_file else None
    estimate = load_estimate(settings.frf_from, info) if settings.frf_from and state is None else None
    runner = CampaignRunner(rig, target.data, settings.config, estimate=estimate, state=state, stop=stop,
                            initial_drive=initial)
    return Prepared(settings=settings, target=target, info=info, runner=runner, resume_dir=resume_dir,
                    target_sha256=digest, campaign_id=str(extra.get("campaign_id", "")))
