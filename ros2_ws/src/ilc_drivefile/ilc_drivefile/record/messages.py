"""The record's messages: JSON events, the FRF arrays and the playout signals, as bytes.

Small messages are built from the real ROS classes and encoded by :func:`.cdr.encode` from their
fields; the bulky TimeHistory and SampleFrame messages go through :mod:`.cdr`'s streaming encoders. Values are JSON-cleaned here
(numpy to Python, NaN/Inf to null) so every event is strict JSON.
"""
from __future__ import annotations

import json
from typing import Any

import numpy as np


def clean(value: Any) -> Any:
    """JSON-safe copy (numpy to Python, NaN/Inf to None): summary.json's :func:`~ilc_drivefile.summary.plain`."""
    from ..summary import plain
    return plain(value)


def serialize(msg: Any) -> bytes:
    """The message's exact CDR (:func:`.cdr.encode`: what strict readers such as rosbags require)."""
    from .cdr import encode
    return encode(msg)


def string_msg(payload: Any) -> bytes:
    """A std_msgs/String holding ``payload`` as strict JSON."""
    from std_msgs.msg import String
    return serialize(String(data=json.dumps(clean(payload), allow_nan=False)))


def header(stamp_ns: int, frame_id: str = ""):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header
    return Header(stamp=Time(sec=int(stamp_ns) // 10**9, nanosec=int(stamp_ns) % 10**9), frame_id=frame_id)


def multi_array(values: np.ndarray, labels: list[str]) -> bytes:
    """A std_msgs/Float64MultiArray of ``values`` (row-major) with one dimension per label."""
    from rig_contract.convert import float64_array
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout
    shape = np.shape(values)
    strides = [int(np.prod(shape[i:])) for i in range(len(shape))]
    layout = MultiArrayLayout(dim=[MultiArrayDimension(label=lab, size=int(size), stride=stride)
                                   for lab, size, stride in zip(labels, shape, strides)], data_offset=0)
    return serialize(Float64MultiArray(layout=layout, data=float64_array(values)))


def frf_arrays(estimate) -> dict[str, bytes]:
    """``/campaign/frf`` (F x M x N x re/im), ``/campaign/frf_freqs`` and ``/campaign/coherence``."""
    frf = np.asarray(estimate.frf)
    parts = np.stack([frf.real, frf.imag], axis=-1)
    return {"/campaign/frf": multi_array(parts, ["frequency", "response", "drive", "re_im"]),
            "/campaign/frf_freqs": multi_array(np.asarray(estimate.freqs, dtype=np.float64), ["frequency"]),
            "/campaign/coherence": multi_array(np.asarray(estimate.coherence, dtype=np.float64),
                                               ["frequency", "response"])}


def without_samples(msg: Any) -> Any:
    """A copy of a rig_msgs/TimeHistory (or PlayoutResult's response) with empty channels'
    samples: the names, units and every other field kept."""
    from rig_msgs.msg import Channel, PlayoutResult, TimeHistory
    if isinstance(msg, PlayoutResult):
        return PlayoutResult(header=msg.header, drive_id=msg.drive_id, result=msg.result, reason=msg.reason,
                             channel=msg.channel, samples_played=msg.samples_played,
                             response=without_samples(msg.response))
    assert isinstance(msg, TimeHistory)
    return TimeHistory(header=msg.header, id=msg.id, rig_name=msg.rig_name, kind=msg.kind, purpose=msg.purpose,
                       iteration=msg.iteration, sample_rate=msg.sample_rate,
                       channels=[Channel(name=c.name, unit=c.unit) for c in msg.channels],
                       deadline_s=msg.deadline_s, lease_s=msg.lease_s)
