"""CDR (little endian, XCDR1 as ROS 2 writes it) of the record's bulky messages, without rclpy.

``rig_msgs/TimeHistory`` is encoded as a size and a lazy sequence of buffers, one channel
at a time, so a 24 x 30 min record is never copied whole; ``rig_msgs/SampleFrame`` is
encoded for many frames at once into a (frames x bytes) numpy array. Both give the bytes
``rclpy.serialization.serialize_message`` gives for the same message (tests compare them).
Every other message of the record is encoded by :func:`encode` from its fields (rosidl
introspection), not by rclpy's serializer, whose output for a message with an empty
``float64[]`` ends in bytes that strict readers refuse.
"""
from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence
from typing import Any, Optional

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
                 frame_id: str = "", precision: Any = None, deadline_s: float = 0.0,
                 lease_s: float = 0.0) -> tuple[int, Iterator[bytes | memoryview]]:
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
    tail = CdrPrefix(offset)              # the drive's deadline and lease (after the channels)
    tail.put("d", float(deadline_s))
    tail.put("d", float(lease_s))
    size = len(ENCAPSULATION) + tail.offset

    def buffers() -> Iterator[bytes | memoryview]:
        yield ENCAPSULATION + bytes(head.buf)
        for i, part in enumerate(parts):
            yield part
            if n:
                col = data[:, i] if precision is None else data[:, i].astype(precision)
                yield memoryview(np.ascontiguousarray(col, dtype="<f8")).cast("B")
        yield bytes(tail.buf)

    return size, buffers()


#: CDR primitive types: (struct code, size) -- numpy takes the same little-endian codes
PRIMITIVES = {"boolean": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "octet": ("B", 1), "uint8": ("B", 1),
              "int8": ("b", 1), "uint16": ("H", 2), "int16": ("h", 2), "uint32": ("I", 4), "int32": ("i", 4),
              "float": ("f", 4), "uint64": ("Q", 8), "int64": ("q", 8), "double": ("d", 8)}


def _element_type(kind: str) -> tuple[str, Optional[int], bool]:
    """(element type, fixed length or None, has a length prefix) of a field type such as
    ``sequence<double>``, ``sequence<rig_msgs/Channel, 4>``, ``double[3]``, ``string<=8``."""
    if kind.startswith("sequence<"):
        return kind[len("sequence<"):-1].split(",")[0].strip(), None, True
    if kind.endswith("]") and "[" in kind:
        base, n = kind[:-1].split("[")
        return base, int(n), False
    return kind, None, False


def _octets(values: Any) -> Any:
    """rclpy gives ``byte``/``octet`` values as bytes objects: as integers."""
    if isinstance(values, (bytes, bytearray)):
        return list(values)
    return [v[0] if isinstance(v, (bytes, bytearray)) else v for v in values]


def _put_value(p: CdrPrefix, kind: str, value: Any) -> None:
    if kind in PRIMITIVES:
        p.put(PRIMITIVES[kind][0], _octets([value])[0] if kind in ("byte", "octet") else value)
    elif kind.startswith("string") or kind.startswith("wstring"):
        p.string(str(value))
    else:
        _put_message(p, value)


def _put_message(p: CdrPrefix, msg: Any) -> None:
    """Every field of a ROS message object, in order, by its type string (rosidl introspection)."""
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        element, fixed, prefixed = _element_type(kind)
        if fixed is None and not prefixed:
            _put_value(p, kind, value)
            continue
        n = len(value)
        if prefixed:
            p.put("I", n)
        if element in PRIMITIVES and n:
            code, size = PRIMITIVES[element]
            p.align(size)
            p.buf += np.asarray(_octets(value) if element in ("byte", "octet") else value, dtype="<" + code).tobytes()
        elif element not in PRIMITIVES:
            for v in value:
                _put_value(p, element, v)


def encode(msg: Any) -> bytes:
    """The CDR (XCDR1, little endian) of any ROS 2 message object: every padding byte zero, and the
    message exactly as long as its fields.

    rclpy's serializer sizes its buffer by an estimate that counts alignment for empty 8-byte
    sequences (an empty ``float64[]``): such a message ends in 4-8 bytes of uninitialised memory
    that strict readers refuse ("CDR message size mismatch" in ``rosbags``); every message of the
    record is encoded here instead (rclpy decodes these bytes to the same message: tested).
    """
    p = CdrPrefix()
    _put_message(p, msg)
    return ENCAPSULATION + bytes(p.buf)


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
