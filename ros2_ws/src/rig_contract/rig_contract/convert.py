"""Samples x channels numpy arrays <-> ``rig_msgs`` messages, without Python loops.

Arrays are samples x channels, float64. The readers also take messages decoded without ROS
(``mcap_ros2``), whose ``samples`` are lists or numpy arrays rather than ``array('d')``.
"""
from __future__ import annotations

import array
from collections.abc import Sequence
from typing import Any, Optional

import numpy as np
from rig_msgs.msg import Channel, TimeHistory
from std_msgs.msg import Header

from .codes import KIND_CODES, PURPOSE_CODES


def float64_array(values: np.ndarray) -> array.array:
    """A numpy array (raveled) as ``array('d')``, the fast form for a ``float64[]`` field."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(np.ravel(values), dtype=np.float64).tobytes())
    return out


def samples_array(samples: Any) -> np.ndarray:
    """A ``float64[]`` field (``array('d')``, list or numpy array) as a float64 numpy array."""
    if isinstance(samples, array.array):
        return np.frombuffer(samples, dtype=np.float64) if samples.typecode == "d" else np.asarray(samples, float)
    return np.asarray(samples, dtype=np.float64)


def channels_msg(names: Sequence[str], units: Sequence[str], data: np.ndarray) -> list[Channel]:
    """The columns of ``data`` (samples x channels) as ``rig_msgs/Channel`` messages."""
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != len(names) or len(units) != len(names):
        raise ValueError(f"data of shape {data.shape} for {len(names)} names and {len(units)} units")
    return [Channel(name=str(n), unit=str(u), samples=float64_array(data[:, i]))
            for i, (n, u) in enumerate(zip(names, units))]


def channels_array(channels: Sequence[Any]) -> np.ndarray:
    """``rig_msgs/Channel`` messages -> samples x channels; ValueError on unequal lengths."""
    if not channels:
        return np.zeros((0, 0))
    cols = [samples_array(c.samples) for c in channels]
    lengths = {c.size for c in cols}
    if len(lengths) != 1:
        raise ValueError(f"channels of unequal lengths {sorted(lengths)}")
    return np.stack(cols, axis=1)


def time_history_msg(data: np.ndarray, *, sample_rate: float, names: Sequence[str], units: Sequence[str],
                     kind: str | int, purpose: str | int = "", iteration: int = -1, record_id: str = "", rig_name: str = "",
                     header: Optional[Header] = None, deadline_s: float = 0.0, lease_s: float = 0.0) -> TimeHistory:
    """samples x channels -> ``rig_msgs/TimeHistory``; ``kind`` and ``purpose`` by name
    (:data:`.codes.KIND_CODES`, :data:`.codes.PURPOSE_CODES`; an empty purpose is unspecified)
    or by code.
    ``rig_name``: for a drive, the rig it is addressed to; for a response, the rig that played it.
    ``deadline_s``, ``lease_s``: a drive's deadline and lease (rig_msgs/TimeHistory; 0: none)."""
    kind_code = kind if isinstance(kind, int) else KIND_CODES[kind]
    purpose_code = purpose if isinstance(purpose, int) else PURPOSE_CODES[purpose or "unspecified"]
    return TimeHistory(header=header or Header(), id=str(record_id), rig_name=str(rig_name), kind=kind_code,
                       purpose=purpose_code, iteration=int(iteration),
                       sample_rate=float(sample_rate), channels=channels_msg(names, units, data),
                       deadline_s=float(deadline_s), lease_s=float(lease_s))


def time_history_array(msg: Any) -> np.ndarray:
    """``rig_msgs/TimeHistory`` (or a decoded copy) -> samples x channels float64."""
    return channels_array(msg.channels)


def channel_names(msg: Any) -> list[str]:
    """The channel names of a TimeHistory or ForceBlock."""
    return [str(c.name) for c in msg.channels]


def channel_units(msg: Any) -> list[str]:
    """The channel units of a TimeHistory or ForceBlock."""
    return [str(c.unit) for c in msg.channels]
