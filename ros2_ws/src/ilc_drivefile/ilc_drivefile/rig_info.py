"""What the ILC side knows of a rig, ROS-graph-free: its status as :class:`RigInfo`, the checks of
it, how two statuses of "the same" rig may differ, the rig client's errors, and small helpers
for the results it sends."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from rig_contract.convert import channel_names, time_history_msg
from rig_contract.qos import STATUS_TOPIC
from rig_msgs.msg import PlayoutResult, RigStatus

class RigError(RuntimeError):
    """The rig did not play a drive: missing, dead, timed out, tripped or rejected (one line)."""


class RigTripped(RigError):
    """An interlock of the rig aborted the playout."""

    def __init__(self, channel: str, reason: str) -> None:
        self.channel = channel
        self.reason = reason
        super().__init__(f"rig tripped on {channel or 'an unnamed channel'}: {reason}")


class RigAborted(RigError):
    """The playout was aborted on request (a stop of the campaign)."""


class RigSilent(RigError):
    """The rig's status heartbeat stopped: it is dead (or frozen)."""


@dataclass(frozen=True)
class RigInfo:
    """What the rig's status says about it."""

    name: str
    sample_rate: float
    drive_channels: list[str]
    drive_units: list[str]
    response_channels: list[str]
    response_units: list[str]
    drive_limits: np.ndarray
    response_limits: np.ndarray
    namespace: str = ""
    kernel: str = ""
    model: str = ""           # the rig's model or type (empty: its status does not say)
    instance: str = ""        # this run of the rig's controller (changes when it restarts; empty: not said)

    @classmethod
    def from_status(cls, st: RigStatus, namespace: str = "") -> "RigInfo":
        return cls(name=st.rig_name, sample_rate=float(st.sample_rate), drive_channels=list(st.drive_channels),
                   drive_units=list(st.drive_units), response_channels=list(st.response_channels),
                   response_units=list(st.response_units),
                   drive_limits=np.asarray(st.drive_limits, dtype=np.float64),
                   response_limits=np.asarray(st.response_limits, dtype=np.float64), namespace=namespace,
                   kernel=str(getattr(st, "kernel", "")), model=str(getattr(st, "model", "")),
                   instance=str(getattr(st, "instance_id", "")))


def check_rig_info(info: RigInfo) -> None:
    """RigError unless the rig's status describes a rig one can iterate on."""
    problems = []
    if not (np.isfinite(info.sample_rate) and info.sample_rate > 0):
        problems.append(f"sample rate {info.sample_rate!r}")
    for what, names, units, limits in (("drive", info.drive_channels, info.drive_units, info.drive_limits),
                                       ("response", info.response_channels, info.response_units,
                                        info.response_limits)):
        if not names or len(set(names)) != len(names):
            problems.append(f"{what} channels {names!r} (none, or not unique)")
        elif len(units) != len(names) or limits.size not in (0, len(names)):
            problems.append(f"{len(names)} {what} channels with {len(units)} units and {limits.size} limits")
        elif limits.size and not np.all(np.isfinite(limits) & (limits > 0)):
            problems.append(f"{what} limits {limits.tolist()!r}")
    if problems:
        raise RigError(f"rig {info.name!r} publishes an unusable status: {'; '.join(problems)}")


def status_namespaces(node: Any) -> list[str]:
    """Namespaces with a ``rig/status`` topic of type rig_msgs/RigStatus ("" for the root)."""
    suffix = "/" + STATUS_TOPIC
    out = []
    for name, types in node.get_topic_names_and_types():
        if name.endswith(suffix) and "rig_msgs/msg/RigStatus" in types:
            out.append(name[:-len(suffix)])
    return sorted(out)


def other_rig(was: RigInfo, now: RigInfo) -> str:
    """How a rig's status now differs from what it said before ("" = the same rig): name, model, kernel,
    sample rate, channels, units and limits."""
    out = []
    for key in ("name", "model", "kernel", "sample_rate", "drive_channels", "response_channels", "drive_units",
                "response_units"):
        a, b = getattr(was, key), getattr(now, key)
        if a != b:
            out.append(f"{key} {a!r} -> {b!r}")
    for key in ("drive_limits", "response_limits"):
        if not np.array_equal(getattr(was, key), getattr(now, key)):
            out.append(f"{key} changed")
    return "; ".join(out)


def expects_pieces(result: PlayoutResult) -> bool:
    """Whether a result's response follows in pieces: samples were played but its response
    has channels without samples (rig_contract.chunks; one message holds every sample)."""
    chans = result.response.channels
    return int(result.samples_played) > 0 and bool(chans) and all(len(c.samples) == 0 for c in chans)


def with_response(result: PlayoutResult, response: np.ndarray) -> PlayoutResult:
    """``result`` with its response's samples (reassembled from pieces), for the record's hook."""
    r = result.response
    full = time_history_msg(response, sample_rate=r.sample_rate, names=channel_names(r),
                            units=[str(c.unit) for c in r.channels], kind=int(r.kind), purpose=int(r.purpose),
                            iteration=int(r.iteration), record_id=r.id, rig_name=r.rig_name, header=r.header)
    return PlayoutResult(header=result.header, drive_id=result.drive_id, result=result.result, reason=result.reason,
                         channel=result.channel, samples_played=result.samples_played, response=full)


def _normalise(namespace: str) -> str:
    ns = str(namespace or "").strip()
    if not ns or ns == "/":
        return ""
    return "/" + ns.strip("/")
