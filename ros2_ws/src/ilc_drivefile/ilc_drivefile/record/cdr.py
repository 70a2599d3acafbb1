"""CDR (little endian, XCDR1 as ROS 2 writes it) of the record's bulky messages, without rclpy.

``rig_msgs/TimeHistory`` is encoded as a size and a lazy sequence of buffers, one channel
at a time, so a 24 x 30 min record is never copied whole; ``rig_msgs/SampleFrame`` is
encoded for many frames at once into a (frames x bytes) numpy array. Both give the bytes
``rclpy.serialization.serialize_message`` gives for the same message (tests compare them).
"""
from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"     # CDR, little endian


class CdrPrefix:
    """Builds the scalar part of a message; offsets count from after the encapsulation header."""

    def __init__(self, start: int = 0) -> None:
        self.buf = bytearray()
        self.start = start

    @property
    def offset(self) -> int:
        return self.start + len(self.buf)

    def align(self, n: int) -> None:
        self.buf += b"\x00" * (-self.offset % n)

    def put(self, fmt: str, value) -> None:
        size = struct.calcsize("<" + fmt)
        self.align(size)
        self.buf += struct.pack("<" + fmt, value)

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self.put("I", len(data))
        self.buf += data


def _stamp(prefix: CdrPrefix, stamp_ns: int, frame_id: str) -> None:
    prefix.put("i", int(stamp_ns) // 10**9)
    prefix.put("I", int(stamp_ns) % 10**9)
    prefix.string(frame_id)


def time_history(*, stamp_ns: int, record_id: str, rig_name: str, kind: int, purpose: int, iteration: int,
                 sample_rate: float, names: Sequence[str], units: Sequence[str], data: np.ndarray,
                 frame_id: str = "", precision: Any = None) -> tuple[int, Iterator[bytes | memoryview]]:
    """``(size, buffers)`` of a ``rig_msgs/TimeHistory`` holding ``data`` (samples x channels).

    The buffers are made as they are consumed: channel ``i`` is rounded to ``precision``
    (a numpy float type, e.g. float32; None: as it is) and converted to float64 only when its
    turn comes.
    """
    n, c = data.shape
    if len(names) != c or len(units) != c:
        raise ValueError(f"data of shape {data.shape} for {len(names)} names and {len(units)} units")
    head = CdrPrefix()
    _stamp(head, stamp_ns, frame_id)
    head.string(record_id)
    head.string(rig_name)
    head.put("B", kind)
    head.put("B", purpose)
    head.put("i", iteration)
    head.put("d", sample_rate)
    head.put("I", c)
    parts: list[bytes] = []
    offset = head.offset
    for name, unit in zip(names, units):
        p = CdrPrefix(offset)
        p.string(str(name))
        p.string(str(unit))
        p.put("I", n)
        if n:
            p.align(8)
        parts.append(bytes(p.buf))
        offset = p.offset + 8 * n
    size = len(ENCAPSULATION) + offset

    def buffers() -> Iterator[bytes | memoryview]:
        yield ENCAPSULATION + bytes(head.buf)
        for i, part in enumerate(parts):
            yield part
            if n:
                col = data[:, i] if precision is None else data[:, i].astype(precision)
                yield memoryview(np.ascontiguousarray(col, dtype="<f8")).cast("B")

    return size, buffers()


def sample_frames(stamps_ns: np.ndarray, values: np.ndarray, *, drive_id: str, iteration: int,
                  frame_id: str = "") -> np.ndarray:
    """``rig_msgs/SampleFrame`` messages, one per row of ``values`` (frames x channels),
    stamped ``stamps_ns``: a (frames x message bytes) uint8 array."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    n, c = values.shape
    head = CdrPrefix()
    _stamp(head, 0, frame_id)
    head.string(drive_id)
    head.put("i", iteration)
    head.put("I", c)
    if c:
        head.align(8)
    body = len(ENCAPSULATION) + len(head.buf)
    out = np.empty((n, body + 8 * c), dtype=np.uint8)
    out[:, :body] = np.frombuffer(ENCAPSULATION + bytes(head.buf), dtype=np.uint8)
    out[:, 4:8] = (stamps_ns // 10**9).astype("<i4").view(np.uint8).reshape(n, 4)
    out[:, 8:12] = (stamps_ns % 10**9).astype("<u4").view(np.uint8).reshape(n, 4)
    out[:, body:] = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(n, 8 * c)
    return out
