"""A rig reached over ROS 2: the core's ``play(drive) -> response`` done with rig_msgs messages.

The ILC side publishes ``rig/drive`` (rig_msgs/TimeHistory, addressed to the rig by
``rig_name``) and waits for the ``rig/playout_result`` carrying the same id; the rig's
``rig/status`` (rig_msgs/RigStatus) tells its name, channels, units, limits and sample rate.
Any rig controller bridge that honours these topics (rig_contract.qos) can be iterated on.
"""
from __future__ import annotations

import threading
import time
import uuid
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from rclpy.node import Node
from rig_contract.codes import RESULT_CODES
from rig_contract.convert import channel_names, time_history_array, time_history_msg
from rig_contract.qos import DRIVE_TOPIC, LATCHED, RELIABLE, RESULT_TOPIC, RESULTS, STATUS_TOPIC
from rig_msgs.msg import PlayoutResult, RigStatus, TimeHistory
from std_msgs.msg import Header


class RigError(RuntimeError):
    """The rig did not play a drive: missing, timed out, tripped or rejected (one-line message)."""


class RigTripped(RigError):
    """An interlock of the rig aborted the playout."""

    def __init__(self, channel: str, reason: str) -> None:
        self.channel = channel
        self.reason = reason
        super().__init__(f"rig tripped on {channel or 'an unnamed channel'}: {reason}")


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

    @classmethod
    def from_status(cls, st: RigStatus) -> "RigInfo":
        return cls(name=st.rig_name, sample_rate=float(st.sample_rate), drive_channels=list(st.drive_channels),
                   drive_units=list(st.drive_units), response_channels=list(st.response_channels),
                   response_units=list(st.response_units),
                   drive_limits=np.asarray(st.drive_limits, dtype=np.float64),
                   response_limits=np.asarray(st.response_limits, dtype=np.float64))


class RosRig:
    """Client side of the rig contract, created on an ILC node that an executor spins elsewhere."""

    def __init__(self, node: Node, *, response_timeout_s: float = 60.0, retries: int = 1,
                 on_result: Optional[Callable[[TimeHistory, PlayoutResult], None]] = None) -> None:
        self.node = node
        self.response_timeout_s = float(response_timeout_s)
        self.retries = int(retries)
        self.on_result = on_result
        self._cond = threading.Condition()
        self._results: dict[str, PlayoutResult] = {}
        self._status: Optional[RigStatus] = None
        self.info: Optional[RigInfo] = None
        self.pub_drive = node.create_publisher(TimeHistory, DRIVE_TOPIC, RELIABLE)
        self.sub_result = node.create_subscription(PlayoutResult, RESULT_TOPIC, self._on_result, RESULTS)
        self.sub_status = node.create_subscription(RigStatus, STATUS_TOPIC, self._on_status, LATCHED)
        self.campaign_tag = uuid.uuid4().hex[:8]
        self._count = 0
        self.last_drive_id = ""           # id of the last drive the rig played to completion

    # -- callbacks (executor thread) -------------------------------------------------------
    def _on_result(self, msg: PlayoutResult) -> None:
        with self._cond:
            self._results[msg.drive_id] = msg
            self._cond.notify_all()

    def _on_status(self, msg: RigStatus) -> None:
        with self._cond:
            self._status = msg
            self._cond.notify_all()

    @property
    def status(self) -> Optional[RigStatus]:
        return self._status

    # -- connection ---------------------------------------------------------------------------
    def wait_for_rig(self, timeout_s: float) -> RigInfo:
        """Wait for the rig's status and for its drive subscription; RigError if none comes."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._status is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RigError(f"no rig: nothing on {self.sub_status.topic_name} within {timeout_s:g} s "
                                   "(is rig_sim or the rig bridge running, on the same ROS_DOMAIN_ID?)")
                self._cond.wait(min(left, 0.1))
            st = self._status
        while self.pub_drive.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                raise RigError(f"no rig: nobody subscribes to {self.pub_drive.topic_name} within {timeout_s:g} s")
            time.sleep(0.05)
        self.info = RigInfo.from_status(st)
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
    def drive_limits(self) -> Optional[np.ndarray]:
        lim = self._require_info().drive_limits
        return lim if lim.size else None

    @property
    def name(self) -> str:
        return self._require_info().name

    def play(self, drive: np.ndarray, purpose: str = "", iteration: int = -1) -> np.ndarray:
        """Publish ``drive`` to the rig and return its response; RigError if it did not play it."""
        info = self._require_info()
        self._count += 1
        drive_id = f"{self.campaign_tag}-{self._count:04d}-{purpose or 'drive'}"
        header = Header(stamp=self.node.get_clock().now().to_msg(), frame_id=info.name)
        msg = time_history_msg(drive, sample_rate=info.sample_rate, names=info.drive_channels,
                               units=info.drive_units, kind="drive", purpose=purpose, iteration=iteration,
                               record_id=drive_id, rig_name=info.name, header=header)
        # generous timeout: the playout's own duration (real-time rigs) plus the configured margin
        timeout = self.response_timeout_s + drive.shape[0] / info.sample_rate
        result = None
        for attempt in range(self.retries + 1):
            self.pub_drive.publish(msg)
            result = self._wait_result(drive_id, timeout)
            if result is not None:
                break
            if attempt < self.retries:
                self.node.get_logger().warning(f"no response to drive {drive_id} within {timeout:.0f} s; retrying")
        if result is None:
            raise RigError(f"no response from the rig to drive {drive_id} within {timeout:.0f} s "
                           f"({self.retries + 1} attempts)")
        if self.on_result is not None:
            self.on_result(msg, result)
        return self._response(result, drive_id, info)

    def _response(self, result: PlayoutResult, drive_id: str, info: RigInfo) -> np.ndarray:
        if result.result == RESULT_CODES["tripped"]:
            raise RigTripped(result.channel, result.reason)
        if result.result != RESULT_CODES["completed"]:
            raise RigError(f"rig did not play drive {drive_id}: {result.reason}")
        self.last_drive_id = drive_id
        names = channel_names(result.response)
        if names != info.response_channels:
            raise RigError(f"response channels {names} differ from the rig status' {info.response_channels}")
        return time_history_array(result.response)

    def _wait_result(self, drive_id: str, timeout: float) -> Optional[PlayoutResult]:
        deadline = time.monotonic() + timeout
        with self._cond:
            while drive_id not in self._results:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))
            return self._results.pop(drive_id)
