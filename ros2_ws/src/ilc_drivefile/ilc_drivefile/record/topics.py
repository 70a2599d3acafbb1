"""The record's table of contents: every topic, its ROS type and the QoS profile it is offered with.

Pure data (no ROS import), so readers such as ``runs`` use the same names as the writer.
QoS profiles are named after :mod:`rig_contract.qos` (``RELIABLE``, ``LATCHED``, ``RESULTS``);
the writer turns them into rosbag2's ``offered_qos_profiles`` channel metadata, so that
``ros2 bag play`` offers a latched topic latched again.
"""
from __future__ import annotations

MCAP_NAME = "campaign.mcap"
PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"

STRING = "std_msgs/msg/String"
TIME_HISTORY = "rig_msgs/msg/TimeHistory"
SAMPLE_FRAME = "rig_msgs/msg/SampleFrame"
MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"

#: topic -> (ROS type, QoS profile name in rig_contract.qos)
TOPICS: dict[str, tuple[str, str]] = {
    "/campaign/parameters": (STRING, "LATCHED"),
    "/campaign/events": (STRING, "RELIABLE"),
    "/campaign/target": (TIME_HISTORY, "LATCHED"),
    "/campaign/drive": (TIME_HISTORY, "RELIABLE"),
    "/campaign/response": (TIME_HISTORY, "RELIABLE"),
    "/campaign/error": (TIME_HISTORY, "RELIABLE"),
    "/campaign/iteration_report": ("rig_msgs/msg/IterationReport", "RELIABLE"),
    "/campaign/frf": (MULTI_ARRAY, "LATCHED"),
    "/campaign/frf_freqs": (MULTI_ARRAY, "LATCHED"),
    "/campaign/coherence": (MULTI_ARRAY, "LATCHED"),
    "/rig/status": ("rig_msgs/msg/RigStatus", "LATCHED"),
    "/rig/drive": (TIME_HISTORY, "RELIABLE"),
    "/rig/playout_result": ("rig_msgs/msg/PlayoutResult", "RESULTS"),
}

#: the decimated frames (rig_msgs/SampleFrame) of each signal kind
FRAME_KINDS = ("target", "drive", "response", "error")
#: purposes whose frames go on the main frame topics (the accepted iteration of each k)
ACCEPTED = ("initial", "iteration")
_OWN_FRAME_TOPICS = {"identification": ("drive", "response"), "estimating": ("drive", "response", "error"),
                     "rejected": ("drive", "response", "error")}


def frame_topic(purpose: str, kind: str) -> str:
    """The SampleFrame topic of one signal kind of a playout of ``purpose``."""
    if purpose in ACCEPTED or kind == "target":
        return f"/campaign/{kind}_frames"
    return f"/campaign/{purpose}/{kind}_frames"


for _kind in FRAME_KINDS:
    TOPICS[frame_topic("initial", _kind)] = (SAMPLE_FRAME, "RELIABLE")
for _purpose, _kinds in _OWN_FRAME_TOPICS.items():
    for _kind in _kinds:
        TOPICS[frame_topic(_purpose, _kind)] = (SAMPLE_FRAME, "RELIABLE")
