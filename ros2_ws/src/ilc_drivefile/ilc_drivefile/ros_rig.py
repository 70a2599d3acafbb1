"""A rig reached over ROS 2: the core's ``play(drive) -> response`` done with rig_msgs messages.

The ILC side finds the rig (its ``rig/status``, in any namespace), publishes ``rig/drive``
(rig_msgs/TimeHistory addressed to the rig by ``rig_name``; a drive above
rig_contract.chunks.CHUNK_BYTES in pieces on ``rig/drive_chunks`` when the rig subscribes to
them) and waits for the ``rig/playout_result`` carrying the same id (its response reassembled
from ``rig/response_chunks`` when it comes in pieces), while it watches the status heartbeat: a rig
silent for three status periods (and at least a second) is dead. On a stop request the playout in flight is
aborted with the rig's ``rig/abort`` service. Any rig bridge that honours these topics
(rig_contract.qos) can be iterated on.
"""
from __future__ import annotations

import threading
import time
import uuid
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from rclpy.node import Node
from rig_contract.chunks import Assembled, ChunkError, PieceBox, chunk_messages, needs_chunks, publish_chunks
from rig_contract.codes import RESULT_CODES
from rig_contract.convert import channel_names, time_history_array, time_history_msg
from rig_contract.qos import (ABORT_SERVICE, CHUNKS, DRIVE_CHUNKS_TOPIC, DRIVE_TOPIC, LATCHED, RELIABLE,
                              RESPONSE_CHUNKS_TOPIC, RESULT_TOPIC, RESULTS, STATUS_TOPIC)
from rig_msgs.msg import PlayoutResult, RigStatus, TimeHistory, TimeHistoryChunk
from std_msgs.msg import Header
from std_srvs.srv import Trigger

#: how long after the first rig is seen the graph is watched for a second one, s (1 s was too
#: short: on a loaded 2-core machine the second of two running rigs appeared later than that, and
#: the campaign ran on the first instead of asking which; 3 s, Fast DDS's default participant
#: announcement period, still lost that race in 2 of 8 runs when a participant missed the initial
#: announcement burst and was found only at the next periodic one; 5 s: 0 of 8; driving the wrong
#: rig costs more than a few seconds)
DISCOVERY_GRACE_S = 5.0
#: heartbeat periods of silence after which the rig is dead
SILENT_PERIODS = 3.0
#: and at least this long, s: a fast heartbeat (0.1-0.2 s) is late by more than three periods
#: whenever the ILC process is busy for a moment (an update, a record write, a loaded machine)
SILENT_MIN_S = 1.0
#: a gap longer than this between two of the client's own liveness checks (polled every 0.1 s)
#: means this process stalled (swapping, a stolen CPU, a call holding the GIL); the excess is not
#: counted as the rig's silence, since the rig's statuses of that time wait unread in our queue
#: (a CI run once saw "silent for 3.0 s" with a 1 s limit: the check itself had not run for 2 s)
CLIENT_STALL_S = 0.5
#: a response in pieces none of which arrived for this long is incomplete (the drive is retried), s
PIECE_IDLE_S = 30.0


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


def status_namespaces(node: Node) -> list[str]:
    """Namespaces with a ``rig/status`` topic of type rig_msgs/RigStatus ("" for the root)."""
    suffix = "/" + STATUS_TOPIC
    out = []
    for name, types in node.get_topic_names_and_types():
        if name.endswith(suffix) and "rig_msgs/msg/RigStatus" in types:
            out.append(name[:-len(suffix)])
    return sorted(out)


class Heartbeat:
    """Arrival times of one rig's status messages, and whether it is still alive."""

    def __init__(self) -> None:
        self.last: Optional[float] = None
        self.intervals: list[float] = []
        self.stated_period = 0.0
        self.since: Optional[float] = None     # when the current wait began (listen())
        self.checked: Optional[float] = None   # when dead() last ran
        self.excused = 0.0                     # this process's own stalls in the current wait, s

    def beat(self, stated_period: float, now: Optional[float] = None) -> None:
        """A status arrived (``now``: its arrival time, default the monotonic clock's now)."""
        now = time.monotonic() if now is None else now
        if self.last is not None:
            self.intervals = (self.intervals + [now - self.last])[-8:]
        self.last = now
        self.stated_period = float(stated_period) if stated_period and stated_period > 0 else 0.0

    @property
    def period(self) -> float:
        """The period the rig states, else the longest recent interval and at least 1 s.

        (A rig also publishes its status on every change of state, so short intervals say
        nothing about the heartbeat.)
        """
        if self.stated_period > 0:
            return self.stated_period
        return max([1.0] + self.intervals)

    def silent_for(self, now: Optional[float] = None) -> float:
        """Seconds since the last status (less this process's excused stalls)."""
        return 0.0 if self.last is None else (time.monotonic() if now is None else now) - self.last

    def limit(self) -> float:
        """Silence after which the rig is dead, s: three periods, at least ``SILENT_MIN_S``."""
        return max(SILENT_PERIODS * self.period, SILENT_MIN_S)

    def listen(self, now: Optional[float] = None) -> None:
        """A wait for the rig begins: :meth:`dead` is polled from here on."""
        self.since = self.checked = time.monotonic() if now is None else now
        self.excused = 0.0

    def dead(self, now: Optional[float] = None) -> bool:
        """Whether the rig has been silent for longer than :meth:`limit` while we listened.

        A gap of more than ``CLIENT_STALL_S`` since the previous call (or :meth:`listen`) is this
        process's own stall, not the rig's silence: its excess moves the last status forward (the
        statuses sent meanwhile are still queued for the executor), and no verdict is given before
        ``CLIENT_STALL_S`` of listening. A rig that really died is still found, ``limit()`` after
        the stall.
        """
        now = time.monotonic() if now is None else now
        if self.since is not None and now - self.since < CLIENT_STALL_S:
            self.checked = now
            return False
        if self.checked is not None and self.last is not None:
            stall = now - self.checked - CLIENT_STALL_S
            if stall > 0:
                self.last = min(now, self.last + stall)
                self.excused += stall
        self.checked = now
        return self.last is not None and self.silent_for(now) > self.limit()


class RosRig:
    """Client side of the rig contract, created on an ILC node that an executor spins elsewhere.

    ``namespace``: where the rig's topics are ("" = find the only rig on the graph);
    ``rig_name``: which rig, when several share a namespace ("" = the only one).
    """

    def __init__(self, node: Node, *, namespace: str = "", rig_name: str = "", response_timeout_s: float = 60.0,
                 retries: int = 1, on_result: Optional[Callable[[TimeHistory, PlayoutResult], None]] = None,
                 stop: Optional[Callable[[], Optional[str]]] = None) -> None:
        self.node = node
        self.namespace = _normalise(namespace)
        self.rig_name = rig_name
        self.response_timeout_s = float(response_timeout_s)
        self.retries = int(retries)
        self.on_result = on_result
        self.stop = stop or (lambda: None)
        self._cond = threading.Condition()
        self._results: dict[str, PlayoutResult] = {}
        self._statuses: dict[str, RigStatus] = {}
        self.heartbeat = Heartbeat()
        self.info: Optional[RigInfo] = None
        self.campaign_tag = uuid.uuid4().hex[:8]
        self._count = 0
        self.last_drive_id = ""           # id of the last drive the rig played to completion
        self.pub_drive = None
        self.pub_drive_chunks = None
        self.connected_namespace: Optional[str] = None
        self._pieces = PieceBox(prefix=self.campaign_tag + "-")

    # -- topics of the chosen rig ------------------------------------------------------------
    def topic(self, relative: str) -> str:
        """The full name of one of the rig's topics (``rig/status`` -> ``/rig_a/rig/status``)."""
        ns = self.connected_namespace if self.connected_namespace is not None else self.namespace
        return f"{ns}/{relative}" if ns else f"/{relative}"

    def _connect(self, namespace: str) -> None:
        if self.connected_namespace == namespace:
            return
        self.connected_namespace = namespace
        n = self.node
        self.pub_drive = n.create_publisher(TimeHistory, self.topic(DRIVE_TOPIC), RELIABLE)
        self.pub_drive_chunks = n.create_publisher(TimeHistoryChunk, self.topic(DRIVE_CHUNKS_TOPIC), CHUNKS)
        self.sub_chunks = n.create_subscription(TimeHistoryChunk, self.topic(RESPONSE_CHUNKS_TOPIC),
                                                self._pieces.add, CHUNKS)
        self.sub_result = n.create_subscription(PlayoutResult, self.topic(RESULT_TOPIC), self._on_result, RESULTS)
        self.sub_status = n.create_subscription(RigStatus, self.topic(STATUS_TOPIC), self._on_status, LATCHED)
        self.abort_client = n.create_client(Trigger, self.topic(ABORT_SERVICE))

    # -- callbacks (executor thread) -------------------------------------------------------
    def _on_result(self, msg: PlayoutResult) -> None:
        with self._cond:
            self._results[msg.drive_id] = msg
            self._cond.notify_all()

    def _on_status(self, msg: RigStatus) -> None:
        with self._cond:
            self._statuses[msg.rig_name] = msg
            if self.info is not None and msg.rig_name == self.info.name:
                self.heartbeat.beat(getattr(msg, "status_period", 0.0))
            self._cond.notify_all()

    def wake(self) -> None:
        """Wake a waiting ``play`` (a stop was requested)."""
        with self._cond:
            self._cond.notify_all()

    @property
    def status(self) -> Optional[RigStatus]:
        return self._statuses.get(self.info.name) if self.info is not None else None

    # -- finding the rig -----------------------------------------------------------------------
    def _choose_namespace(self, deadline: float) -> str:
        if self.namespace:
            return self.namespace
        first_seen: Optional[float] = None
        while True:
            found = status_namespaces(self.node)
            now = time.monotonic()
            if found and first_seen is None:
                first_seen = now
            if len(found) > 1:
                raise RigError(f"{len(found)} rigs visible, in namespaces {', '.join(repr(f or '/') for f in found)}: "
                               "choose one with rig_namespace:=<namespace>")
            if found and (now - first_seen >= DISCOVERY_GRACE_S or now >= deadline):
                return found[0]
            if now >= deadline:
                raise RigError(f"no rig: no {STATUS_TOPIC} topic on the graph within the timeout "
                               "(is rig_sim or the rig bridge running, on the same ROS_DOMAIN_ID?)")
            time.sleep(0.05)

    def _choose_status(self, deadline: float, timeout_s: float) -> RigStatus:
        first: Optional[float] = None
        with self._cond:
            while True:
                now = time.monotonic()
                names = sorted(self._statuses)
                if names and first is None:
                    first = now
                if self.rig_name and self.rig_name in self._statuses:
                    return self._statuses[self.rig_name]
                if not self.rig_name and len(names) > 1:
                    raise RigError(f"{len(names)} rigs share the namespace {self.connected_namespace or '/'!r}: "
                                   f"{', '.join(map(repr, names))}; choose one with rig_name:=<name>")
                if not self.rig_name and names and (now - first >= min(DISCOVERY_GRACE_S, 0.5) or now >= deadline):
                    publishers = self.node.count_publishers(self.topic(STATUS_TOPIC))
                    if publishers > 1:
                        raise RigError(f"{publishers} rigs publish {self.topic(STATUS_TOPIC)} under the one name "
                                       f"{names[0]!r}: give each its own rig_name or namespace")
                    return self._statuses[names[0]]
                if now >= deadline:
                    seen = f"; it sees {', '.join(map(repr, names))}" if names else ""
                    want = f" named {self.rig_name!r}" if self.rig_name else ""
                    raise RigError(f"no rig{want}: nothing on {self.topic(STATUS_TOPIC)} within {timeout_s:g} s{seen}")
                self._cond.wait(min(deadline - now, 0.1))

    def wait_for_rig(self, timeout_s: float) -> RigInfo:
        """Find the rig, wait for its status and its drive subscription; RigError if there is none
        or more than one to choose from."""
        deadline = time.monotonic() + timeout_s
        self._connect(self._choose_namespace(deadline))
        st = self._choose_status(deadline, timeout_s)
        assert self.pub_drive is not None
        while self.pub_drive.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                raise RigError(f"no rig: nobody subscribes to {self.pub_drive.topic_name} within {timeout_s:g} s")
            time.sleep(0.05)
        info = RigInfo.from_status(st, self.connected_namespace or "")
        check_rig_info(info)
        with self._cond:
            self.info = info
            self.heartbeat.beat(getattr(st, "status_period", 0.0))
        return self.info

    def _require_info(self) -> RigInfo:
        if self.info is None:
            raise RigError("rig not connected: call wait_for_rig first")
        return self.info

    # -- the Rig protocol of the campaign core ---------------------------------------------
    @property
    def sample_rate(self) -> float:
        return self._require_info().sample_rate

    @property
    def drive_channels(self) -> list[str]:
        return self._require_info().drive_channels

    @property
    def response_channels(self) -> list[str]:
        return self._require_info().response_channels

    @property
    def drive_limits(self) -> Optional[np.ndarray]:
        lim = self._require_info().drive_limits
        return lim if lim.size else None

    @property
    def response_limits(self) -> Optional[np.ndarray]:
        lim = self._require_info().response_limits
        return lim if lim.size else None

    @property
    def name(self) -> str:
        return self._require_info().name

    def play(self, drive: np.ndarray, purpose: str = "", iteration: int = -1) -> np.ndarray:
        """Publish ``drive`` to the rig and return its response; RigError if it did not play it.

        A drive above :data:`rig_contract.chunks.CHUNK_BYTES` goes in pieces when the rig
        subscribes to them, and a response that comes in pieces is reassembled; a missing
        answer or missing pieces are retried with the same drive id (the rig answers a
        retried id from its cache, it does not play it twice).
        """
        info = self._require_info()
        self._count += 1
        drive_id = f"{self.campaign_tag}-{self._count:04d}-{purpose or 'drive'}"
        header = Header(stamp=self.node.get_clock().now().to_msg(), frame_id=info.name)
        fields = dict(sample_rate=info.sample_rate, names=info.drive_channels, units=info.drive_units, kind="drive",
                      purpose=purpose, iteration=iteration, record_id=drive_id, rig_name=info.name, header=header)
        assert self.pub_drive is not None and self.pub_drive_chunks is not None
        chunked = needs_chunks(drive) and self.pub_drive_chunks.get_subscription_count() > 0
        msg = time_history_msg(drive[:0] if chunked else drive, **fields)   # as published (no samples: in pieces)
        # generous timeout: the playout's own duration (real-time rigs) plus the configured margin
        timeout = self.response_timeout_s + drive.shape[0] / info.sample_rate
        for attempt in range(self.retries + 1):
            self._check_alive(info, drive_id)
            self._send(drive, msg, fields, chunked)
            result = self._wait_result(drive_id, timeout, info)
            why = f"no response to drive {drive_id} within {timeout:.0f} s"
            if result is not None:
                t2 = time.monotonic()
                pieces = self._wait_pieces(drive_id) if expects_pieces(result) else None
                if pieces is not None or not expects_pieces(result):
                    return self._answered(msg, result, pieces, drive_id, info, t2)
                if self.stop():
                    raise RigAborted(f"stopped while the response of drive {drive_id} arrived in pieces")
                why = (f"response of drive {drive_id}: {self._pieces.describe_missing(drive_id)} "
                       f"after {PIECE_IDLE_S:g} s")
            if attempt < self.retries:
                self.node.get_logger().warning(f"{why}; retrying")
        raise RigError(f"{why} ({self.retries + 1} attempts)")

    def _send(self, drive: np.ndarray, msg: TimeHistory, fields: dict, chunked: bool) -> None:
        t1 = time.monotonic()
        if chunked:
            assert self.pub_drive_chunks is not None
            count, acked = publish_chunks(self.pub_drive_chunks, chunk_messages(drive, **fields))
            how = f"{count} pieces" + ("" if acked else " (not all acknowledged in time)")
        else:
            assert self.pub_drive is not None
            self.pub_drive.publish(msg)
            how = "one message"
        self.node.get_logger().debug(f"rig client: drive {msg.id} sent: {drive.nbytes / 1e6:.1f} MB in {how}, "
                                     f"{time.monotonic() - t1:.3f} s")

    def _wait_pieces(self, drive_id: str) -> Optional[Assembled]:
        try:
            return self._pieces.wait(drive_id, PIECE_IDLE_S, self.stop)
        except ChunkError as exc:
            raise RigError(f"response of drive {drive_id}: {exc}") from None

    def _answered(self, msg: TimeHistory, result: PlayoutResult, pieces: Optional[Assembled], drive_id: str,
                  info: RigInfo, t2: float) -> np.ndarray:
        """The response of a result (and its pieces), after the ``on_result`` hook saw both messages."""
        if self.on_result is not None:
            self.on_result(msg, result if pieces is None or result.result == RESULT_CODES["completed"]
                           else with_response(result, pieces.data))
        response = self._response(result, drive_id, info, pieces)
        self.node.get_logger().debug(f"rig client: drive {drive_id} answered: {response.nbytes / 1e6:.1f} MB"
                                     + (" in pieces" if pieces is not None else "")
                                     + f", reassembled/converted in {time.monotonic() - t2:.3f} s")
        return response

    def _check_alive(self, info: RigInfo, drive_id: str) -> None:
        if self.heartbeat.dead():
            raise RigError(f"rig {info.name!r} is silent: no status for {self.heartbeat.silent_for():.1f} s "
                           f"(limit {SILENT_PERIODS:g} periods of {self.heartbeat.period:.3g} s, at least {SILENT_MIN_S:g} s"
                           + (f"; {self.heartbeat.excused:.1f} s of this client's own stalls not counted"
                              if self.heartbeat.excused > 0.05 else "") + ") "
                           f"during drive {drive_id}")

    def _response(self, result: PlayoutResult, drive_id: str, info: RigInfo,
                  pieces: Optional[Assembled] = None) -> np.ndarray:
        if result.result == RESULT_CODES["tripped"]:
            raise RigTripped(result.channel, result.reason)
        if result.result == RESULT_CODES["aborted"]:
            raise RigAborted(f"drive {drive_id} aborted on the rig after {result.samples_played} samples"
                             + (f": {result.reason}" if result.reason else ""))
        if result.result != RESULT_CODES["completed"]:
            raise RigError(f"rig did not play drive {drive_id}: {result.reason}")
        self.last_drive_id = drive_id
        names = pieces.names if pieces is not None else channel_names(result.response)
        if names != info.response_channels:
            raise RigError(f"response channels {names} differ from the rig status' {info.response_channels}")
        return pieces.data if pieces is not None else time_history_array(result.response)

    def _wait_result(self, drive_id: str, timeout: float, info: RigInfo) -> Optional[PlayoutResult]:
        deadline = time.monotonic() + timeout
        with self._cond:
            self.heartbeat.listen()
            while drive_id not in self._results:
                if self.stop():
                    return self._abort(drive_id)
                self._check_alive(info, drive_id)
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.1))
            return self._results.pop(drive_id)

    def _abort(self, drive_id: str, wait_s: float = 1.5) -> PlayoutResult:
        """Ask the rig to abort the playout in flight; its RESULT_ABORTED (or whatever comes) or RigAborted."""
        if not self.abort_client.service_is_ready():
            raise RigAborted(f"stopped while the rig played drive {drive_id}; the rig offers no "
                             f"{self.topic(ABORT_SERVICE)} service, so it plays the drive to its end")
        self.abort_client.call_async(Trigger.Request())
        deadline = time.monotonic() + wait_s
        while drive_id not in self._results and time.monotonic() < deadline:
            self._cond.wait(0.05)
        if drive_id in self._results:
            return self._results.pop(drive_id)
        raise RigAborted(f"stopped while the rig played drive {drive_id} (no answer to the abort within {wait_s:g} s)")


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
