"""Reading a campaign record without ROS, also one cut short by a crash.

The file is read linearly (so a record without footer reads up to its last complete
chunk): :func:`scan` yields the top-level records and stops at a tear;
:func:`iter_messages` yields ``(topic, log_time_ns, raw cdr bytes)`` of the wanted topics,
decompressing only the chunks whose message indexes name one of them. Decoders:
:func:`time_history` (numpy, fast for 24 x 30 min records), :func:`json_string`
(``std_msgs/String``), and :func:`decoder_for` (``mcap_ros2`` for any other type).
Every problem with the file is a :class:`RecordError` naming it.
"""
from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_DATA_END, OP_METADATA = 0x07, 0x0F, 0x0C
MAX_RECORD = 8 << 30


class RecordError(Exception):
    """The record cannot be read; ``str()`` is one line naming the file and the reason."""


@dataclass
class Status:
    """What a linear read found: ``truncated`` (no footer), the reason it stopped, and where."""

    truncated: bool = True
    error: str = ""
    end_offset: int = 0            # where the last complete top-level record ends
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)   # id -> name, encoding, data
    channels: dict[int, tuple[str, int, str]] = field(default_factory=dict)    # id -> topic, schema, encoding


def _open(path: str | os.PathLike):
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise RecordError(f"{os.fspath(path)}: cannot open: {exc.strerror or exc}") from None
    try:
        magic = fh.read(8)
    except OSError as exc:
        fh.close()
        raise RecordError(f"{os.fspath(path)}: cannot read: {exc.strerror or exc}") from None
    if magic != MAGIC:
        fh.close()
        raise RecordError(f"{os.fspath(path)}: not an MCAP file (it does not start with the MCAP magic)")
    return fh


def scan(path: str | os.PathLike, status: Optional[Status] = None) -> Iterator[tuple[int, int, bytes]]:
    """``(opcode, file offset, body)`` of every complete top-level record, in file order."""
    st = status if status is not None else Status()
    st.end_offset = 8
    with _open(path) as fh:
        while True:
            offset = fh.tell()
            head = fh.read(9)
            if len(head) < 9:
                st.error = "the file ends inside a record header" if head else "the file ends without a footer"
                return
            op, length = struct.unpack("<BQ", head)
            if length > MAX_RECORD or (op == OP_CHUNK and length == 0):
                st.error = f"an incomplete record (opcode {op:#04x}) at byte {offset}"
                return
            body = fh.read(length)
            if len(body) < length:
                st.error = f"the file ends inside a record (opcode {op:#04x}) at byte {offset}"
                return
            st.end_offset = offset + 9 + length
            if op == OP_SCHEMA:
                sid, = struct.unpack_from("<H", body)
                name, pos = _string(body, 2)
                enc, pos = _string(body, pos)
                n, = struct.unpack_from("<I", body, pos)
                st.schemas[sid] = (name, enc, body[pos + 4:pos + 4 + n])
            elif op == OP_CHANNEL:
                cid, sid = struct.unpack_from("<HH", body)
                topic, pos = _string(body, 4)
                enc, _ = _string(body, pos)
                st.channels.setdefault(cid, (topic, sid, enc))
            if op == OP_FOOTER:
                if fh.read(9) != MAGIC:
                    st.error = f"the footer at byte {offset} is not followed by the closing magic"
                    return
                yield op, offset, body
                st.truncated = False
                st.error = ""
                return
            yield op, offset, body


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    n, = struct.unpack_from("<I", buf, pos)
    return buf[pos + 4:pos + 4 + n].decode("utf-8"), pos + 4 + n


@dataclass
class Chunk:
    offset: int
    body: bytes
    index_channels: set[int] = field(default_factory=set)


def chunk_records(body: bytes, validate: bool = True) -> Iterator[tuple[int, int, bytes]]:
    """``(opcode, offset in the chunk, record body)`` of the records in a chunk record's body
    (decompressed by ``mcap``: zstd, lz4 or none; ValueError when size or CRC do not match)."""
    import io
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    from mcap.stream_reader import get_chunk_data_stream
    chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
    stream, size = get_chunk_data_stream(chunk, validate_crc=validate)
    if size != chunk.uncompressed_size:
        raise ValueError(f"chunk holds {size} bytes, its header says {chunk.uncompressed_size}")
    while stream.count + 9 <= size:
        pos = stream.count
        op, length = stream.read1(), stream.read8()
        yield op, pos, stream.read(length)


def iter_messages(path: str | os.PathLike, topics: Optional[set[str]] = None,
                  status: Optional[Status] = None) -> Iterator[tuple[str, int, bytes]]:
    """``(topic, log_time_ns, cdr data)`` of the messages of ``topics`` (all when None), in
    file order, up to the last complete chunk of a record cut short (see ``status``)."""
    st = status if status is not None else Status()
    held: Optional[Chunk] = None

    def wanted(cid: int) -> bool:
        ch = st.channels.get(cid)
        return ch is not None and (topics is None or ch[0] in topics)

    def messages(chunk: Chunk) -> Iterator[tuple[str, int, bytes]]:
        if chunk.index_channels and not any(wanted(c) for c in chunk.index_channels):
            return
        try:
            for op, _, rec in chunk_records(chunk.body):
                if op == OP_MESSAGE:
                    yield from _message(rec)
        except Exception as exc:  # zstd/CRC errors: a damaged chunk is where the reading stops
            st.truncated, st.error = True, f"chunk at byte {chunk.offset}: {exc}"
            raise _Stop from None

    def _message(rec: bytes) -> Iterator[tuple[str, int, bytes]]:
        cid, _seq, log_time = struct.unpack_from("<HIQ", rec)
        if wanted(cid):
            yield st.channels[cid][0], log_time, rec[22:]

    try:
        for op, offset, body in scan(path, st):
            if op == OP_MESSAGE_INDEX and held is not None:
                held.index_channels.add(struct.unpack_from("<H", body)[0])
                continue
            if held is not None:
                yield from messages(held)
                held = None
            if op == OP_CHUNK:
                held = Chunk(offset, body)
            elif op == OP_MESSAGE:
                yield from _message(body)
        if held is not None:
            yield from messages(held)
    except _Stop:
        return


class _Stop(Exception):
    pass


# -- decoders ------------------------------------------------------------------------------
def json_string(data: bytes) -> Any:
    """The JSON payload of a std_msgs/String (None when it is not JSON)."""
    n, = struct.unpack_from("<I", data, 4)
    try:
        return json.loads(data[8:8 + n - 1].decode("utf-8"))
    except ValueError:
        return None


@dataclass
class TimeHistoryRecord:
    """A decoded rig_msgs/TimeHistory; ``data`` is samples x channels float64."""

    stamp_ns: int
    id: str
    rig_name: str
    kind: int
    purpose: int
    iteration: int
    sample_rate: float
    names: list[str]
    units: list[str]
    data: np.ndarray


class _Cdr:
    def __init__(self, data: bytes) -> None:
        self.buf = memoryview(data)[4:]
        self.pos = 0

    def take(self, fmt: str):
        size = struct.calcsize("<" + fmt)
        self.pos += -self.pos % size
        value, = struct.unpack_from("<" + fmt, self.buf, self.pos)
        self.pos += size
        return value

    def string(self) -> str:
        n = self.take("I")
        text = bytes(self.buf[self.pos:self.pos + n - 1]).decode("utf-8") if n else ""
        self.pos += n
        return text


def time_history(data: bytes, samples: bool = True) -> TimeHistoryRecord:
    """Decode a rig_msgs/TimeHistory (CDR, little endian) with numpy; ``samples=False`` stops
    after the scalar fields (``names``, ``units`` empty, ``data`` 0 x 0)."""
    c = _Cdr(data)
    sec, nsec = c.take("i"), c.take("I")
    c.string()
    rid, rig = c.string(), c.string()
    kind, purpose, iteration, fs = c.take("B"), c.take("B"), c.take("i"), c.take("d")
    names, units, cols = [], [], []
    if not samples:
        return TimeHistoryRecord(sec * 10**9 + nsec, rid, rig, kind, purpose, iteration, fs, [], [], np.zeros((0, 0)))
    for _ in range(c.take("I")):
        names.append(c.string())
        units.append(c.string())
        n = c.take("I")
        if n:
            c.pos += -c.pos % 8
        cols.append(np.frombuffer(c.buf, dtype="<f8", count=n, offset=c.pos))
        c.pos += 8 * n
    lengths = {a.size for a in cols}
    if len(lengths) > 1:
        raise ValueError(f"channels of unequal lengths {sorted(lengths)}")
    arr = np.stack(cols, axis=1) if cols else np.zeros((0, 0))
    return TimeHistoryRecord(sec * 10**9 + nsec, rid, rig, kind, purpose, iteration, fs, names, units, arr)


def record_events(path: str | os.PathLike) -> tuple[list[dict[str, Any]], dict[str, Any], Status]:
    """The ``/campaign/events`` and ``/campaign/parameters`` of a record, and the read status."""
    events: list[dict[str, Any]] = []
    params: dict[str, Any] = {}
    st = Status()
    for topic, _, data in iter_messages(path, {"/campaign/events", "/campaign/parameters"}, st):
        value = json_string(data)
        if not isinstance(value, dict):
            continue
        if topic == "/campaign/parameters":
            params = value
        else:
            events.append(value)
    return events, params, st


def purpose_codes(status: Status) -> dict[str, int]:
    """``{purpose name: code}`` from the record's own rig_msgs/TimeHistory definition."""
    from rig_contract.definitions import constants_from_definition
    for name, _enc, data in status.schemas.values():
        if name in ("rig_msgs/msg/TimeHistory", "rig_msgs/TimeHistory"):
            return constants_from_definition(data.decode("utf-8").split("\n" + "=" * 80)[0], "PURPOSE_")
    return {}


def decoder_for(status: Status, topic: str):
    """An ``mcap_ros2`` decoder (bytes -> message object) for a topic of the record."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    for cid, (name, sid, enc) in status.channels.items():
        if name == topic:
            sname, senc, sdata = status.schemas[sid]
            return DecoderFactory().decoder_for(enc, Schema(id=sid, name=sname, encoding=senc, data=sdata))
    raise KeyError(topic)
