"""Topic names and QoS profiles of the rig contract, defined once for both sides.

Names are relative, so a rig in a namespace (``rig_sim --ros-args -r __ns:=/rig_a``) moves
them together. ``rig/drive`` is volatile on purpose: a rig (or bridge) that restarts must never
replay a stale drive it finds latched; results and status are transient local so a late joiner
sees the last ones. Records too large for one message travel in pieces on the volatile chunk
topics (:mod:`rig_contract.chunks`); a late joiner gets a result's pieces by retrying its drive.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: reliable, volatile, the last 10: commands and reports
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
#: reliable, transient local, the last one: status and target (latched)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: reliable, transient local, the last 4 playout results (a retried drive finds its answer)
RESULTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=4, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: reliable, volatile, keep last 32: the pieces of a large record (rig_contract.chunks), published
#: in windows of 8 acknowledged pieces, so none leaves the history unacknowledged
CHUNKS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=32, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
#: reliable, volatile, a deeper queue for the streamed force blocks
STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

DRIVE_TOPIC = "rig/drive"
DRIVE_CHUNKS_TOPIC = "rig/drive_chunks"
RESULT_TOPIC = "rig/playout_result"
RESPONSE_CHUNKS_TOPIC = "rig/response_chunks"
STREAM_TOPIC = "rig/force_stream"
STATUS_TOPIC = "rig/status"
LEASE_TOPIC = "rig/playout_lease"
RESET_SERVICE = "rig/reset"
ABORT_SERVICE = "rig/abort"
DIAGNOSTICS_TOPIC = "/diagnostics"
TARGET_TOPIC = "ilc/target"
REPORT_TOPIC = "ilc/iteration_report"

#: topic -> the QoS profile both sides use
TOPIC_QOS: dict[str, QoSProfile] = {
    DRIVE_TOPIC: RELIABLE,
    DRIVE_CHUNKS_TOPIC: CHUNKS,
    RESULT_TOPIC: RESULTS,
    RESPONSE_CHUNKS_TOPIC: CHUNKS,
    STREAM_TOPIC: STREAM,
    STATUS_TOPIC: LATCHED,
    LEASE_TOPIC: RELIABLE,
    DIAGNOSTICS_TOPIC: RELIABLE,
    TARGET_TOPIC: LATCHED,
    REPORT_TOPIC: RELIABLE,
}


def qos_yaml(profile: QoSProfile) -> str:
    """The profile as rosbag2 writes a channel's ``offered_qos_profiles``: a YAML list of one.

    Policy numbers are the rmw enum values (history 1 keep last; reliability 1 reliable;
    durability 1 transient local, 2 volatile); durations not set by our profiles are written
    as rosbag2 writes "infinite" (sec 9223372036, nsec 854775807).
    """
    never = "\n    sec: 9223372036\n    nsec: 854775807"
    return (f"- history: {int(profile.history.value)}\n  depth: {int(profile.depth)}\n"
            f"  reliability: {int(profile.reliability.value)}\n  durability: {int(profile.durability.value)}\n"
            f"  deadline:{never}\n  lifespan:{never}\n  liveliness: 1\n"
            f"  liveliness_lease_duration:{never}\n  avoid_ros_namespace_conventions: false\n")
