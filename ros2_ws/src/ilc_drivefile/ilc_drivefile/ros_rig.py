"""A rig reached over ROS 2: the core's ``play(drive) -> response`` done with rig_msgs messages.

The ILC side finds the rig (its ``rig/status``, in any namespace), publishes ``rig/drive``
(rig_msgs/TimeHistory addressed to the rig by ``rig_name``; a drive above
rig_contract.chunks.CHUNK_BYTES in pieces on ``rig/drive_chunks`` when the rig subscribes to
them) and waits for the ``rig/playout_result`` carrying the same id (its response reassembled
from ``rig/response_chunks`` when it comes in pieces), while it watches the status heartbeat: a rig
silent for three status periods (and at least a second) is dead. While it waits it renews its lease
on the drive (``rig/playout_lease``; the drive carries the lease and its deadline), and it resends
the drive at once when the rig restarted (another instance id in its status) or reports idle for
more than two status periods (:mod:`.rig_watch`). What it gives up on -- a dead rig, a timeout, a
stop -- it aborts: the lease revoked and the rig's ``rig/abort`` service called (best effort; on a
stop it waits for the answer). Any rig bridge that honours these topics (rig_contract.qos) can be
iterated on.
"""
from __future__ import annotations

import threading
import time
import uuid
from dataclasses import replace
from typing import Callable, Optional

import numpy as np
from rclpy.node import Node
from rig_contract.chunks import Assembled, ChunkError, PieceBox, chunk_messages, needs_chunks, publish_chunks
from rig_contract.codes import RESULT_CODES, STATE_CODES
from rig_contract.convert import channel_names, time_history_array, time_history_msg
from rig_contract.qos import (ABORT_SERVICE, CHUNKS, DRIVE_CHUNKS_TOPIC, DRIVE_TOPIC, LATCHED, LEASE_TOPIC, RELIABLE,
                              RESPONSE_CHUNKS_TOPIC, RESULT_TOPIC, RESULTS, STATUS_TOPIC)
from rig_msgs.msg import PlayoutLease, PlayoutResult, RigStatus, TimeHistory, TimeHistoryChunk
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from .rig_discovery import DISCOVERY_GRACE_S, DISCOVERY_SETTLE_S, RigDiscovery  # noqa: F401
from .rig_info import (RigAborted, RigError, RigInfo, RigSilent, RigTripped, _normalise, check_rig_info,  # noqa: F401
                       expects_pieces, other_rig, status_namespaces, with_response)
from .rig_watch import (CLIENT_STALL_S, LEASE_PERIOD_S, SILENT_MIN_S, SILENT_PERIODS, Heartbeat, InFlight,  # noqa: F401
                        StatusSeen, fresh, lease_for)

#: a response in pieces none of which arrived for this long is incomplete (the drive is retried), s
PIECE_IDLE_S = 30.0


class RosRig(RigDiscovery):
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
        self.joined = time.monotonic()             # when discovery started (the node is on the graph)
        self._cond = threading.Condition()
        self._results: dict[str, PlayoutResult] = {}
        self._statuses: dict[str, RigStatus] = {}
        self.heartbeat = Heartbeat()
        self.info: Optional[RigInfo] = None
        self.campaign_tag = uuid.uuid4().hex[:8]
        self.drive_label = ""             # in a drive set: the target's name, in every drive id
        self._count = 0
        self.last_drive_id = ""           # id of the last drive the rig played to completion
        self.pub_drive = None
        self.pub_drive_chunks = None
        self.pub_lease = None
        self.connected_namespace: Optional[str] = None
        self._pieces = PieceBox(prefix=self.campaign_tag + "-")
        self._inflight: Optional[InFlight] = None   # the drive waited for, watched for a restarted rig

    def _connect(self, namespace: str) -> None:
        if self.connected_namespace == namespace:
            return
        self.connected_namespace = namespace
        n = self.node
        self.pub_drive = n.create_publisher(TimeHistory, self.topic(DRIVE_TOPIC), RELIABLE)
        self.pub_drive_chunks = n.create_publisher(TimeHistoryChunk, self.topic(DRIVE_CHUNKS_TOPIC), CHUNKS)
        self.pub_lease = n.create_publisher(PlayoutLease, self.topic(LEASE_TOPIC), RELIABLE)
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
                if self._inflight is not None:
                    self._inflight.status(StatusSeen(idle=msg.state == STATE_CODES["idle"], drive_id=msg.drive_id,
                                                     instance=str(getattr(msg, "instance_id", "")),
                                                     at=time.monotonic()))
            self._cond.notify_all()

    def wake(self) -> None:
        """Wake a waiting ``play`` (a stop was requested)."""
        with self._cond:
            self._cond.notify_all()

    def play(self, drive: np.ndarray, purpose: str = "", iteration: int = -1) -> np.ndarray:
        """Publish ``drive`` to the rig and return its response; RigError if it did not play it.

        A drive above :data:`rig_contract.chunks.CHUNK_BYTES` goes in pieces when the rig
        subscribes to them, and a response that comes in pieces is reassembled; a missing
        answer or missing pieces are retried with the same drive id (the rig answers a
        retried id from its cache, it does not play it twice), and so is a drive a restarted
        or idle rig lost (:class:`~.rig_watch.InFlight`). A drive given up is aborted.
        """
        info = self._require_info()
        self._count += 1
        label = f"{self.drive_label}-" if self.drive_label else ""
        drive_id = f"{self.campaign_tag}-{label}{self._count:04d}-{purpose or 'drive'}"
        header = Header(stamp=self.node.get_clock().now().to_msg(), frame_id=info.name)
        fields = dict(sample_rate=info.sample_rate, names=info.drive_channels, units=info.drive_units, kind="drive",
                      purpose=purpose, iteration=iteration, record_id=drive_id, rig_name=info.name, header=header,
                      lease_s=lease_for(self.heartbeat.period))
        assert self.pub_drive is not None and self.pub_drive_chunks is not None
        chunked = needs_chunks(drive) and self.pub_drive_chunks.get_subscription_count() > 0
        msg = time_history_msg(drive[:0] if chunked else drive, **fields)   # as published (no samples: in pieces)
        try:
            return self._attempts(drive, msg, fields, chunked, drive_id)
        except RigSilent:
            self._give_up(drive_id)
            raise
        finally:
            with self._cond:
                self._inflight = None

    def _attempts(self, drive: np.ndarray, msg: TimeHistory, fields: dict, chunked: bool, drive_id: str) -> np.ndarray:
        info = self._require_info()
        # generous timeout: the playout's own duration (real-time rigs) plus the configured margin
        timeout = self.response_timeout_s + drive.shape[0] / info.sample_rate
        first_sent = time.monotonic()
        for attempt in range(self.retries + 1):
            self._check_alive(info, drive_id)
            info = self._check_instance(info)
            # the rig may not play it once the client stopped waiting for it (every attempt left)
            msg.deadline_s = fields["deadline_s"] = float((self.retries + 1 - attempt) * timeout)
            with self._cond:
                self._inflight = InFlight(drive_id, info.instance, self.heartbeat.period)
            self._send(drive, msg, fields, chunked)
            result = self._wait_result(drive_id, timeout, info, lambda: self._send(drive, msg, fields, chunked),
                                       first_sent)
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
            elif attempt == self.retries:
                self._give_up(drive_id)
            if attempt < self.retries:
                self.node.get_logger().warning(f"{why}; retrying")
        raise RigError(f"{why} ({self.retries + 1} attempts)")

    def _check_instance(self, info: RigInfo) -> RigInfo:
        """The rig as its latest status describes it: a rig restarted since the last drive must be
        the same rig (RigError otherwise); its new instance is taken up."""
        with self._cond:
            st = self._statuses.get(info.name)
        now = RigInfo.from_status(st, info.namespace) if st is not None else info
        if not now.instance or now.instance == info.instance:
            return info
        differs = other_rig(info, now)
        if differs:
            raise RigError(f"rig {info.name!r} restarted as another rig ({differs}); the campaign does not "
                           "continue on it")
        self.node.get_logger().warning(f"rig {info.name!r} restarted (instance {info.instance[:8]} -> "
                                       f"{now.instance[:8]})")
        self.info = replace(info, instance=now.instance)
        return self.info

    def _lease(self, drive_id: str, elapsed_s: float) -> None:
        """Renew (elapsed_s >= 0) or revoke (< 0) the lease on a drive (rig/playout_lease)."""
        if self.pub_lease is not None and self.info is not None:
            self.pub_lease.publish(PlayoutLease(header=Header(stamp=self.node.get_clock().now().to_msg()),
                                                drive_id=drive_id, rig_name=self.info.name, elapsed_s=float(elapsed_s)))

    def _give_up(self, drive_id: str) -> None:
        """Best effort, not waited for: the lease on the drive revoked and the rig asked to abort it
        (a rig that resumes must not finish a drive nobody waits for)."""
        try:
            self._lease(drive_id, -1.0)
            if self.abort_client.service_is_ready():
                self.abort_client.call_async(Trigger.Request())
                self.node.get_logger().warning(f"gave drive {drive_id} up: its lease revoked and the rig asked to "
                                               f"abort it ({self.topic(ABORT_SERVICE)})")
        except Exception as exc:  # the graph may be going away: best effort only
            self.node.get_logger().warning(f"gave drive {drive_id} up; could not ask the rig to abort it: {exc}")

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
            raise RigSilent(f"rig {info.name!r} is silent: no status for {self.heartbeat.silent_for():.1f} s "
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

    def _wait_result(self, drive_id: str, timeout: float, info: RigInfo, resend: Callable[[], None],
                     first_sent: float) -> Optional[PlayoutResult]:
        """The rig's answer, or None after ``timeout``; meanwhile the lease is renewed and the drive
        resent when the rig restarted or lost it (the timeout then starts again)."""
        deadline = time.monotonic() + timeout
        renewed = 0.0
        with self._cond:
            self.heartbeat.listen()
            while drive_id not in self._results:
                if self.stop():
                    return self._abort(drive_id)
                self._check_alive(info, drive_id)
                now = time.monotonic()
                if now - renewed >= LEASE_PERIOD_S and fresh(self.heartbeat, now):
                    self._lease(drive_id, now - first_sent)
                    renewed = now
                why = self._inflight.due(now) if self._inflight is not None else ""
                if why:
                    info = self._resend(why, info, resend)
                    deadline = time.monotonic() + timeout
                    continue
                left = deadline - now
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.1))
            return self._results.pop(drive_id)

    def _resend(self, why: str, info: RigInfo, resend: Callable[[], None]) -> RigInfo:
        """Send the drive in flight again now (called with the condition held; released while sending)."""
        st = self._statuses.get(info.name)
        instance = str(getattr(st, "instance_id", "")) if st is not None else ""
        if instance and instance != info.instance:
            now = RigInfo.from_status(st, info.namespace)
            differs = other_rig(info, now)
            if differs:
                raise RigError(f"rig {info.name!r} restarted as another rig ({differs}); the campaign does not "
                               "continue on it")
            info = self.info = replace(info, instance=instance)
        assert self._inflight is not None
        self._inflight.resent(instance, why)
        self.node.get_logger().warning(f"{why}: resending it now")
        self._cond.release()
        try:
            resend()
        finally:
            self._cond.acquire()
        return info

    def _abort(self, drive_id: str, wait_s: float = 1.5) -> PlayoutResult:
        """Ask the rig to abort the playout in flight; its RESULT_ABORTED (or whatever comes) or RigAborted."""
        self._lease(drive_id, -1.0)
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
