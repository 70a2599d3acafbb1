"""Finding the rig on the graph: the part of :class:`~.ros_rig.RosRig` that chooses a rig and reads its status.

A rig is found by its ``rig/status`` topic in any namespace (or the one asked for), then by its
name among the statuses there (or the only one); :meth:`RigDiscovery.wait_for_rig` returns the
:class:`~.rig_info.RigInfo` its status describes, and the properties of the campaign core's Rig
protocol (sample rate, channels, limits, name) read it.
"""
from __future__ import annotations

import threading
import time
from typing import Optional

import numpy as np
from rclpy.node import Node
from rig_contract.qos import STATUS_TOPIC
from rig_msgs.msg import RigStatus

from .rig_info import RigError, RigInfo, check_rig_info, status_namespaces
from .rig_watch import Heartbeat

#: how long after this process joined the graph (the rig client was made) it is watched for a second
#: rig before the only one seen is taken, s. Discovery needs this much: a participant that misses
#: the initial announcement burst is found at the next periodic one (Fast DDS: every 3 s); measured
#: from the first rig seen, 1 s lost the race on a loaded 2-core machine, 3 s lost it in 2 of 8 runs,
#: 5 s in none. Counted from the join, not from the first sighting, so the watch overlaps the start
#: of iterate and of a rig started with it (the demo) instead of adding 5 s after the rig appears.
DISCOVERY_GRACE_S = 5.0
#: and at least this long after the first rig was seen, s
DISCOVERY_SETTLE_S = 0.5

class RigDiscovery:
    """The rig client's discovery and rig description (a base of :class:`~.ros_rig.RosRig`, which
    makes the node's endpoints in ``_connect`` and fills ``_statuses`` from the status topic)."""

    node: Node
    namespace: str
    rig_name: str
    joined: float
    connected_namespace: Optional[str]
    info: Optional[RigInfo]
    heartbeat: Heartbeat
    _cond: threading.Condition
    _statuses: dict[str, RigStatus]
    pub_drive: object

    def _connect(self, namespace: str) -> None:
        raise NotImplementedError

    # -- topics of the chosen rig ------------------------------------------------------------
    def topic(self, relative: str) -> str:
        """The full name of one of the rig's topics (``rig/status`` -> ``/rig_a/rig/status``)."""
        ns = self.connected_namespace if self.connected_namespace is not None else self.namespace
        return f"{ns}/{relative}" if ns else f"/{relative}"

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
            if found and ((now - self.joined >= DISCOVERY_GRACE_S and now - first_seen >= DISCOVERY_SETTLE_S)
                          or now >= deadline):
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
                if not self.rig_name and names and (now - first >= DISCOVERY_SETTLE_S or now >= deadline):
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

