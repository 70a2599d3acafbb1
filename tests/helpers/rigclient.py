"""A minimal client of the rig contract over ROS, for tests that talk to rig_sim in one process."""
from __future__ import annotations

import threading
import time
from typing import Callable, Optional

import numpy as np

FS = 256.0


def wait_for(pred: Callable[[], bool], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return bool(pred())


class RigClient:
    """A node that publishes drives and collects results, status, force blocks and diagnostics."""

    def __init__(self, ros, namespace: Optional[str] = None, name: str = "rig_client") -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from rig_contract import qos
        from rig_msgs.msg import ForceBlock, PlayoutResult, RigStatus, TimeHistory
        from std_srvs.srv import Trigger
        self.node = ros.add(Node(name, context=ros.context, namespace=namespace))
        self._lock = threading.Lock()
        self.results: list = []
        self.status: list = []
        self.blocks: list = []
        self.diagnostics: list = []
        self.pub = self.node.create_publisher(TimeHistory, qos.DRIVE_TOPIC, qos.RELIABLE)
        self.node.create_subscription(PlayoutResult, qos.RESULT_TOPIC, self._keep(self.results), qos.RESULTS)
        self.node.create_subscription(RigStatus, qos.STATUS_TOPIC, self._keep(self.status), qos.LATCHED)
        self.node.create_subscription(ForceBlock, qos.STREAM_TOPIC, self._keep(self.blocks), qos.STREAM)
        self.node.create_subscription(DiagnosticArray, qos.DIAGNOSTICS_TOPIC, self._keep(self.diagnostics),
                                      qos.RELIABLE)
        self.reset_client = self.node.create_client(Trigger, qos.RESET_SERVICE)
        self.abort_client = self.node.create_client(Trigger, "rig/abort")

    def _keep(self, into: list) -> Callable:
        def cb(msg) -> None:
            with self._lock:
                into.append(msg)
        return cb

    def latest_status(self):
        with self._lock:
            return self.status[-1] if self.status else None

    def wait_rig(self, subscribers: int = 1, timeout: float = 10.0):
        assert wait_for(lambda: self.latest_status() is not None and
                        self.pub.get_subscription_count() >= subscribers, timeout), "no rig"
        return self.latest_status()

    def send(self, data: np.ndarray, *, drive_id: str, rig_name: str, channels=None, units=None,
             sample_rate: float = FS, purpose: str = "iteration", iteration: int = 1) -> None:
        from rig_contract.convert import time_history_msg
        st = self.latest_status()
        self.pub.publish(time_history_msg(
            np.asarray(data, dtype=float), sample_rate=sample_rate, names=channels or list(st.drive_channels),
            units=units or list(st.drive_units), kind="drive", purpose=purpose, iteration=iteration,
            record_id=drive_id, rig_name=rig_name))

    def answers(self, drive_id: str) -> list:
        with self._lock:
            return [r for r in self.results if r.drive_id == drive_id]

    def result(self, drive_id: str, timeout: float = 20.0):
        assert wait_for(lambda: bool(self.answers(drive_id)), timeout), f"no answer to {drive_id}"
        return self.answers(drive_id)[0]

    def call(self, client, timeout: float = 10.0):
        from std_srvs.srv import Trigger
        assert client.wait_for_service(timeout_sec=timeout)
        future = client.call_async(Trigger.Request())
        assert wait_for(future.done, timeout)
        return future.result()


def sine_drive(seconds: float, amp: float = 100.0) -> np.ndarray:
    n = int(seconds * FS)
    d = np.zeros((n, 3))
    d[:, 0] = amp * np.sin(np.linspace(0, 2 * np.pi * seconds * 2, n)) * np.sin(np.linspace(0, np.pi, n)) ** 2
    return d
