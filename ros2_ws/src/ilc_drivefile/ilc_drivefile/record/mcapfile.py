"""A streaming MCAP file writer that keeps the file valid between writes.

Records are those of the MCAP spec (https://mcap.dev/spec), serialized with the ``mcap``
package's record classes; what this adds to ``mcap.writer.Writer``:

* schema and channel records go in the data section, outside chunks, so a reader of a
  file cut short knows every channel without decompressing a chunk;
* chunks are streamed: a message is a size and a sequence of buffers, compressed into the
  file as they come (zstd, one frame per chunk), so a 177 MB message is never held twice;
* many small messages of the same shape go in as one numpy array (:func:`pack_messages`);
* :meth:`McapFile.checkpoint` ends the file with a complete summary (schemas, channels,
  statistics, chunk and metadata indexes, summary offsets) and footer, then fsyncs. The next
  write truncates that summary and continues the data section. Between writes the file is
  therefore a complete MCAP that any reader opens (``mcap.reader.make_reader``, seeking or
  not); a process killed *while* writing leaves the completed chunks and a torn tail, which
  :mod:`.recover` turns into a complete file again.
"""
from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Union

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (AttachmentIndex, Channel, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")          # opcode, length, channel, sequence, log, publish
MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size            # 31
_MESSAGE_DTYPE = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                           ("log_time", "<u8"), ("publish_time", "<u8")])
Buffer = Union[bytes, bytearray, memoryview]


@dataclass
class Entry:
    """Part of a chunk: ``size`` bytes of message records given by ``buffers``, and the index
    of the messages in it: per message its channel, log time and offset from the entry start."""

    size: int
    buffers: Iterable[Buffer]
    channels: np.ndarray
    log_times: np.ndarray
    offsets: np.ndarray


def message_entry(channel_id: int, sequence: int, log_time: int, size: int, buffers: Iterable[Buffer]) -> Entry:
    """One message of ``size`` bytes of data given as buffers (streamed, never joined)."""
    head = _MESSAGE_HEAD.pack(int(Opcode.MESSAGE), 22 + size, channel_id, sequence, log_time, log_time)

    def chain():
        yield head
        yield from buffers

    return Entry(MESSAGE_HEAD_SIZE + size, chain(), np.array([channel_id]), np.array([log_time], dtype=np.int64),
                 np.array([0], dtype=np.int64))


def pack_messages(channel_id: int, first_sequence: int, log_times: np.ndarray, data: np.ndarray) -> np.ndarray:
    """Message records of equally long messages: ``data`` (messages x bytes) -> (messages x record bytes)."""
    n, length = data.shape
    head = np.empty(n, dtype=_MESSAGE_DTYPE)
    head["op"] = int(Opcode.MESSAGE)
    head["length"] = 22 + length
    head["channel"] = channel_id
    head["sequence"] = (first_sequence + np.arange(n)) % (1 << 32)
    head["log_time"] = log_times
    head["publish_time"] = log_times
    return np.concatenate([head.view(np.uint8).reshape(n, MESSAGE_HEAD_SIZE), data], axis=1)


def rows_entry(records: Sequence[np.ndarray], channels: Sequence[int], log_times: np.ndarray) -> Entry:
    """Interleaved packed records: row ``i`` of every array in ``records`` in turn (same row count)."""
    block = np.concatenate(records, axis=1) if len(records) > 1 else records[0]
    n, width = block.shape
    widths = np.array([r.shape[1] for r in records])
    starts = np.concatenate([[0], np.cumsum(widths)[:-1]])
    offsets = (np.arange(n)[:, None] * width + starts[None, :]).ravel()
    chans = np.tile(np.asarray(channels), n)
    times = np.repeat(np.asarray(log_times, dtype=np.int64), len(records))
    return Entry(block.size, [memoryview(np.ascontiguousarray(block)).cast("B")], chans, times, offsets)


@dataclass
class SummaryState:
    """What the summary section lists: schemas, channels, chunk and metadata indexes, counts."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    metadata_indexes: list[MetadataIndex] = field(default_factory=list)
    attachment_indexes: list[AttachmentIndex] = field(default_factory=list)   # (another writer's, recovered)
    counts: dict[int, int] = field(default_factory=dict)
    start_time: int = 0
    end_time: int = 0

    def count(self, times: np.ndarray, channels: np.ndarray) -> None:
        """Add messages (their log times and channel ids) to the statistics."""
        if not len(times):
            return
        if not self.counts:
            self.start_time, self.end_time = int(times.min()), int(times.max())
        self.start_time = min(self.start_time, int(times.min()))
        self.end_time = max(self.end_time, int(times.max()))
        ids, counts = np.unique(channels, return_counts=True)
        for cid, n in zip(ids.tolist(), counts.tolist()):
            self.counts[cid] = self.counts.get(cid, 0) + n


class McapFile:
    """Writes one MCAP file; not thread safe (one writer thread owns it)."""

    def __init__(self, path: str | os.PathLike, *, profile: str, library: str, compression_level: int = 3,
                 fsync: bool = True, append: bool = False) -> None:
        """A new file, or with ``append`` an existing complete one continued: its summary is
        read back and the data section goes on where it ended."""
        self.path = os.fspath(path)
        self._fsync = fsync
        self._cctx = zstandard.ZstdCompressor(level=compression_level)
        self._summary_at: int | None = None    # where the provisional summary starts (DataEnd)
        if append:
            self._state, self._summary_at = read_state(self.path)
            self._fh = _open_own(self.path, os.O_RDWR)
            return
        self._state = SummaryState()
        self._fh = _open_own(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC)
        self._fh.write(MAGIC)
        self._fh.write(_record(Header(profile=profile, library=library)))

    @property
    def schemas(self) -> dict[int, Schema]:
        return self._state.schemas

    @property
    def channels(self) -> dict[int, Channel]:
        return self._state.channels

    @property
    def counts(self) -> dict[int, int]:
        return self._state.counts

    # -- registration --------------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._state.schemas) + 1
        schema = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._state.schemas[sid] = schema
        self._reopen()
        self._fh.write(_record(schema))
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]) -> int:
        cid = len(self._state.channels) + 1
        channel = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata))
        self._state.channels[cid] = channel
        self._reopen()
        self._fh.write(_record(channel))
        return cid

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._reopen()
        offset = self._fh.tell()
        rec = _record(Metadata(name=name, metadata=dict(data)))
        self._fh.write(rec)
        self._state.metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))

    # -- chunks ----------------------------------------------------------------------------
    def write_chunk(self, entries: Sequence[Entry]) -> None:
        """One zstd chunk holding ``entries``, then its message indexes.

        The record's length is patched in last: a chunk whose length field is still 0 is one
        that a crash interrupted."""
        entries = [e for e in entries if e.size]
        if not entries:
            return
        self._reopen()
        size = sum(e.size for e in entries)
        times = np.concatenate([e.log_times for e in entries])
        t0, t1 = int(times.min()), int(times.max())
        start = self._fh.tell()
        head = struct.pack("<BQQQQI", int(Opcode.CHUNK), 0, t0, t1, size, 0) + struct.pack("<I", 4) + b"zstd"
        self._fh.write(head + struct.pack("<Q", 0))
        data_start = self._fh.tell()
        crc = 0
        with self._cctx.stream_writer(self._fh, size=size, closefd=False) as zw:
            for buf in (b for e in entries for b in e.buffers):
                crc = zlib.crc32(buf, crc)
                zw.write(buf)
        end = self._fh.tell()
        self._fh.seek(start + 1 + 8 * 4)
        self._fh.write(struct.pack("<I", crc))
        self._fh.seek(data_start - 8)
        self._fh.write(struct.pack("<Q", end - data_start))
        self._fh.seek(start + 1)
        self._fh.write(struct.pack("<Q", end - start - 9))
        self._fh.seek(end)
        offsets, base = [], 0
        for e in entries:
            offsets.append(e.offsets + base)
            base += e.size
        index_offsets = self._write_message_indexes(np.concatenate([e.channels for e in entries]), times,
                                                    np.concatenate(offsets))
        self._state.chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=start, chunk_length=end - start,
            message_index_offsets=index_offsets, message_index_length=self._fh.tell() - end, compression="zstd",
            compressed_size=end - data_start, uncompressed_size=size))
        self._count(times, np.concatenate([e.channels for e in entries]))

    def _write_message_indexes(self, channels: np.ndarray, times: np.ndarray, offsets: np.ndarray) -> dict[int, int]:
        return write_message_indexes(self._fh, channels, times, offsets)

    def _count(self, times: np.ndarray, channels: np.ndarray) -> None:
        self._state.count(times, channels)

    # -- summary -----------------------------------------------------------------------------
    def _reopen(self) -> None:
        """Drop the provisional summary before more data goes in."""
        if self._summary_at is not None:
            self._fh.seek(self._summary_at)
            self._fh.truncate()
            self._summary_at = None

    def checkpoint(self) -> None:
        """End the file with a complete summary and footer and push it to disk."""
        if self._summary_at is None:
            self._summary_at = self._fh.tell()
            self._fh.write(_record(DataEnd(data_section_crc=0)))
            self._fh.write(summary_bytes(self._state, self._fh.tell()))
        self._fh.flush()
        if self._fsync:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh.closed:
            return
        try:
            self.checkpoint()
        finally:
            self._fh.close()

    @property
    def message_count(self) -> int:
        return sum(self._state.counts.values())


def _open_own(path: str, flags: int):
    """The file at ``path`` opened for writing without following a symbolic link (ELOOP if it is one):
    a record never writes through a link to a file elsewhere."""
    fd = os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    return os.fdopen(fd, "r+b")


def read_state(path: str) -> tuple[SummaryState, int]:
    """The summary of a complete file, and where its DataEnd record starts (to continue it)."""
    from mcap.reader import SeekingReader
    with open(path, "rb") as fh:
        reader = SeekingReader(fh)
        summary = reader.get_summary()
        fh.seek(-(8 + 9 + 20), os.SEEK_END)
        op, _length, summary_start = struct.unpack("<BQQ", fh.read(17))
        data_end = summary_start - 13
        fh.seek(data_end)
        if op != int(Opcode.FOOTER) or summary is None or fh.read(1) != bytes([int(Opcode.DATA_END)]):
            raise ValueError(f"{path}: no summary to continue the file from")
    st = summary.statistics
    state = SummaryState(schemas=dict(summary.schemas), channels=dict(summary.channels),
                         chunk_indexes=list(summary.chunk_indexes), metadata_indexes=list(summary.metadata_indexes),
                         attachment_indexes=list(summary.attachment_indexes),
                         counts=dict(st.channel_message_counts) if st else {},
                         start_time=st.message_start_time if st else 0, end_time=st.message_end_time if st else 0)
    return state, data_end


def write_message_indexes(fh, channels: np.ndarray, times: np.ndarray, offsets: np.ndarray) -> dict[int, int]:
    """The MessageIndex records of a chunk just written to ``fh`` (one per channel, entries
    sorted by log time); returns channel id -> file offset of its index record."""
    out: dict[int, int] = {}
    for cid in np.unique(channels):
        sel = channels == cid
        order = np.lexsort((offsets[sel], times[sel]))
        pairs = np.stack([times[sel][order], offsets[sel][order]], axis=1).astype("<u8")
        out[int(cid)] = fh.tell()
        body = struct.pack("<HI", int(cid), pairs.nbytes) + pairs.tobytes()
        fh.write(struct.pack("<BQ", int(Opcode.MESSAGE_INDEX), len(body)) + body)
    return out


def record_bytes(rec) -> bytes:
    """One record (an ``mcap.records`` object) as bytes."""
    return _record(rec)


def _record(rec) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return b.end()


def summary_bytes(state: SummaryState, summary_start: int) -> bytes:
    """Summary section, summary offsets, footer and closing magic for a file whose summary
    starts at ``summary_start`` (right after the DataEnd record)."""
    b = RecordBuilder()
    groups = []

    def group(opcode: Opcode, records) -> None:
        first = b.count
        for r in records:
            r.write(b)
        if b.count > first:
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + first,
                                        group_length=b.count - first))

    group(Opcode.SCHEMA, state.schemas.values())
    group(Opcode.CHANNEL, state.channels.values())
    group(Opcode.STATISTICS, [Statistics(
        message_count=sum(state.counts.values()), schema_count=len(state.schemas),
        channel_count=len(state.channels), attachment_count=len(state.attachment_indexes),
        metadata_count=len(state.metadata_indexes),
        chunk_count=len(state.chunk_indexes), message_start_time=state.start_time,
        message_end_time=state.end_time, channel_message_counts=dict(state.counts))])
    group(Opcode.CHUNK_INDEX, state.chunk_indexes)
    group(Opcode.ATTACHMENT_INDEX, state.attachment_indexes)
    group(Opcode.METADATA_INDEX, state.metadata_indexes)
    offsets_start = summary_start + b.count
    for g in groups:
        g.write(b)
    data = b.end()
    crc = zlib.crc32(data)
    crc = zlib.crc32(struct.pack("<BQQQ", int(Opcode.FOOTER), 20, summary_start, offsets_start), crc)
    return data + _record(Footer(summary_start=summary_start, summary_offset_start=offsets_start,
                                 summary_crc=crc)) + MAGIC
