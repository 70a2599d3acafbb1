"""``runs recover``: an MCAP record cut short by a crash made a complete file again.

A writer killed while writing (SIGKILL, power cut) leaves every record it completed, then a
torn tail and no summary or footer; the indexed readers (``mcap.reader.make_reader`` on a
file, Foxglove's fast path) need those. :func:`recover` copies the complete records verbatim
(header, schemas, channels, metadata, attachments, every chunk whose size and CRC check out),
writes fresh message indexes for each chunk, puts messages written outside chunks into chunks
of their own, then writes the summary -- listing every schema and channel, also those defined
inside chunks, as other writers (the ``mcap`` library's) put them -- the footer and the magic.
The result replaces the file atomically; the original is kept as ``<name>.truncated``
(``.truncated.1`` ... if that exists). A file that is not an MCAP record (no magic, or no
header record after it) or that holds no complete message is refused and left as it is.
"""
from __future__ import annotations

import io
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Optional

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd, MetadataIndex, Schema

from ..core.atomic import OutputError, atomic_open
from .mcapfile import MAGIC, SummaryState, record_bytes, summary_bytes, write_message_indexes
from .reader import (OP_CHANNEL, OP_CHUNK, OP_DATA_END, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_METADATA, OP_SCHEMA,
                     RecordError, Status, chunk_records, json_string, scan)

OP_ATTACHMENT = 0x09
_COPIED = {OP_SCHEMA, OP_CHANNEL, OP_METADATA, OP_ATTACHMENT}
#: messages found outside chunks are gathered into chunks of about this size
LOOSE_CHUNK_BYTES = 4 << 20
EVENTS_TOPIC = "/campaign/events"


@dataclass
class Recovery:
    """What :func:`recover` did."""

    path: str                      # the recovered (now complete) file
    kept: str                      # the original, cut short
    messages: int = 0
    chunks: int = 0
    bytes_kept: int = 0
    bytes_dropped: int = 0
    reason: str = ""               # why the original stopped where it did
    last_playout: Optional[dict[str, Any]] = None     # the last complete playout's event
    messages_by_topic: dict[str, int] = field(default_factory=dict)


def _kept_name(path: Path) -> Path:
    kept = path.with_name(path.name + ".truncated")
    i = 1
    while os.path.lexists(kept):
        kept = path.with_name(f"{path.name}.truncated.{i}")
        i += 1
    return kept


def is_complete(path: str | os.PathLike) -> bool:
    """True when the file ends with a footer (nothing to recover)."""
    st = Status()
    for _ in scan(path, st):
        pass
    return not st.truncated


class _Sink(io.RawIOBase):
    """A write-only stream that keeps nothing (a dry run of the recovery counts what it would write)."""

    def __init__(self) -> None:
        self.pos = 0

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:
        n = len(memoryview(b))
        self.pos += n
        return n

    def tell(self) -> int:
        return self.pos


def check_recoverable(path: str | os.PathLike) -> Recovery:
    """What :func:`recover` would keep, without writing anything; RecordError if it would refuse."""
    path = Path(path)
    rec = Recovery(path=str(path), kept="")
    _rewrite(path, _Sink(), rec)
    _refuse_empty(path, rec)
    return rec


def check_continuable(path: str | os.PathLike) -> None:
    """RecordError unless a resumed campaign can continue the record at ``path``: none yet (or
    empty), a complete one whose summary reads back, or one cut short that recovers."""
    from .mcapfile import read_state
    from .resume import recorded_state
    p = Path(path)
    if not p.exists() or p.stat().st_size == 0:
        return
    if is_complete(p):
        try:
            read_state(str(p))
        except Exception as exc:  # mcap's reader: a summary that does not parse
            raise RecordError(f"{p}: its summary cannot be read back ({type(exc).__name__}: {exc})") from None
        recorded_state(p)
        return
    check_recoverable(p)


def _refuse_empty(path: Path, rec: Recovery) -> None:
    if rec.messages == 0:
        raise RecordError(f"{path}: nothing to recover: no complete message before "
                          f"{rec.reason or 'the end of the file'}; the file is left as it is")


def recover(path: str | os.PathLike) -> Recovery:
    """Recover ``path`` in place (see the module docstring); RecordError if it is complete, not an
    MCAP record, a symbolic link or holds nothing to recover (the file untouched), OutputError if
    the result cannot be written."""
    path = Path(path)
    if path.is_symlink():
        raise RecordError(f"{path}: is a symbolic link (to {os.readlink(path)}); recover the file itself")
    if is_complete(path):
        raise RecordError(f"{path}: the record is complete (it has its footer); nothing to recover")
    kept = _kept_name(path)
    rec = Recovery(path=str(path), kept=str(kept))
    linked = False
    try:
        with atomic_open(path) as out:
            _rewrite(path, out, rec)
            _refuse_empty(path, rec)
            _keep(path, kept)          # the original, before the result replaces it
            linked = True
    except BaseException:
        if linked:
            try:
                os.unlink(kept)
            except OSError:
                pass
        raise
    rec.bytes_dropped = os.path.getsize(kept) - rec.bytes_kept
    return rec


def _keep(path: Path, kept: Path) -> None:
    import shutil
    try:
        os.link(path, kept, follow_symlinks=False)
    except OSError:
        try:
            shutil.copy2(path, kept)
        except OSError as exc:
            raise OutputError(kept, f"cannot keep the original: {exc.strerror or exc}", exc.errno) from None


class _Rewriter:
    """The state of one rewrite: the output, what the summary will list, loose messages."""

    def __init__(self, out: BinaryIO, rec: Recovery) -> None:
        self.out, self.rec = out, rec
        self.state = SummaryState()
        self.events_id: Optional[int] = None
        self.loose: list[bytes] = []
        self.loose_bytes = 0

    def learn(self, op: int, body: bytes) -> None:
        """A schema or channel record (top level or inside a chunk) for the summary."""
        if op == OP_SCHEMA:
            schema = Schema.read(ReadDataStream(io.BytesIO(body)))
            self.state.schemas.setdefault(schema.id, schema)
        elif op == OP_CHANNEL:
            channel = Channel.read(ReadDataStream(io.BytesIO(body)))
            self.state.channels.setdefault(channel.id, channel)
            if channel.topic == EVENTS_TOPIC:
                self.events_id = channel.id

    def copy(self, op: int, body: bytes) -> None:
        self.flush_loose()
        pos = self.out.tell()
        raw = struct.pack("<BQ", op, len(body)) + body
        self.out.write(raw)
        if op in (OP_SCHEMA, OP_CHANNEL):
            self.learn(op, body)
        elif op == OP_METADATA:
            name_len, = struct.unpack_from("<I", body)
            self.state.metadata_indexes.append(MetadataIndex(offset=pos, length=len(raw),
                                                             name=body[4:4 + name_len].decode("utf-8")))
        elif op == OP_ATTACHMENT:
            a = Attachment.read(ReadDataStream(io.BytesIO(body)))
            self.state.attachment_indexes.append(AttachmentIndex(
                offset=pos, length=len(raw), log_time=a.log_time, create_time=a.create_time,
                data_size=len(a.data), name=a.name, media_type=a.media_type))

    def chunk(self, body: bytes, offset: int, st: Status) -> bool:
        """Copy a chunk that decompresses and checks out, with fresh message indexes; False at the tear."""
        try:
            index = _chunk_index(body, self)
        except Exception as exc:  # a chunk that does not decompress or check out: the tear
            st.error = f"chunk at byte {offset}: {exc}"
            return False
        self.flush_loose()
        self._write_chunk(struct.pack("<BQ", OP_CHUNK, len(body)) + body, body, index)
        for cid, data in index["events"]:
            self._event(cid, data)
        return True

    def _write_chunk(self, raw: bytes, body: bytes, index: dict[str, Any]) -> None:
        out, state = self.out, self.state
        start = out.tell()
        out.write(raw)
        end = out.tell()
        channels, times, offsets = index["channels"], index["times"], index["offsets"]
        offs = write_message_indexes(out, channels, times, offsets)
        t0, t1, size = struct.unpack_from("<QQQ", body)
        state.chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=start, chunk_length=end - start,
            message_index_offsets=offs, message_index_length=out.tell() - end, compression=index["compression"],
            compressed_size=index["compressed"], uncompressed_size=size))
        state.count(times, channels)
        self.rec.chunks += 1

    def _event(self, cid: int, data: bytes) -> None:
        if cid == self.events_id:
            ev = json_string(data) if len(data) >= 8 else None
            if isinstance(ev, dict) and ev.get("event") == "playout":
                self.rec.last_playout = ev

    def message(self, body: bytes) -> None:
        """A message outside any chunk: gathered into a chunk of its own."""
        self.loose.append(struct.pack("<BQ", OP_MESSAGE, len(body)) + body)
        self.loose_bytes += len(body) + 9
        if self.loose_bytes >= LOOSE_CHUNK_BYTES:
            self.flush_loose()

    def flush_loose(self) -> None:
        if not self.loose:
            return
        data = b"".join(self.loose)
        self.loose, self.loose_bytes = [], 0
        channels, times, offsets, pos = [], [], [], 0
        while pos < len(data):
            length, = struct.unpack_from("<Q", data, pos + 1)
            cid, _seq, log_time = struct.unpack_from("<HIQ", data, pos + 9)
            channels.append(cid)
            times.append(log_time)
            offsets.append(pos)
            self._event(cid, data[pos + 9 + 22:pos + 9 + length])
            pos += 9 + length
        t = np.array(times, dtype=np.int64)
        body = struct.pack("<QQQI", int(t.min()), int(t.max()), len(data), zlib.crc32(data)) + \
            struct.pack("<I", 0) + struct.pack("<Q", len(data)) + data
        index = {"channels": np.array(channels, dtype=np.int64), "times": t,
                 "offsets": np.array(offsets, dtype=np.int64), "compression": "", "compressed": len(data)}
        self._write_chunk(struct.pack("<BQ", OP_CHUNK, len(body)) + body, body, index)


def _rewrite(source: Path, out: BinaryIO, rec: Recovery) -> None:
    """The complete records of ``source`` into ``out``, then its summary and footer."""
    st = Status()
    w = _Rewriter(out, rec)
    out.write(MAGIC)
    first = True
    for op, offset, body in scan(source, st):
        if first:
            if op != OP_HEADER:
                raise RecordError(f"{source}: not an MCAP record: the magic is followed by a record of opcode "
                                  f"{op:#04x}, not a header")
            _check_header(source, body)
            out.write(struct.pack("<BQ", op, len(body)) + body)
            first = False
        elif op in _COPIED:
            w.copy(op, body)
        elif op == OP_CHUNK:
            if not w.chunk(body, offset, st):
                break
        elif op == OP_MESSAGE:
            w.message(body)
        elif op in (OP_DATA_END, OP_FOOTER):
            break
    if first:
        raise RecordError(f"{source}: not an MCAP record: no header record after the magic ({st.error})")
    w.flush_loose()
    rec.reason = st.error
    rec.bytes_kept = out.tell()
    out.write(record_bytes(DataEnd(data_section_crc=0)))
    out.write(summary_bytes(w.state, out.tell()))
    rec.messages = sum(w.state.counts.values())
    rec.messages_by_topic = {w.state.channels[c].topic if c in w.state.channels else str(c): n
                             for c, n in sorted(w.state.counts.items())}
    missing = sorted(set(w.state.counts) - set(w.state.channels))
    if missing:
        raise RecordError(f"{source}: messages of channel {missing[0]} whose channel record is not in the file")


def _check_header(source: Path, body: bytes) -> None:
    from mcap.records import Header
    try:
        Header.read(ReadDataStream(io.BytesIO(body)))
    except Exception as exc:  # the header's strings do not parse: not a record
        raise RecordError(f"{source}: not an MCAP record: its header does not parse ({exc})") from None


def _chunk_index(body: bytes, w: _Rewriter) -> dict[str, Any]:
    """Message channels, log times and offsets of a chunk (validated), and its event messages;
    the schemas and channels the chunk defines go to the summary."""
    channels, times, offsets, events = [], [], [], []
    defined: list[tuple[int, bytes]] = []
    for op, pos, data in chunk_records(body, validate=True):
        if op == OP_MESSAGE:
            cid, _seq, log_time = struct.unpack_from("<HIQ", data)
            channels.append(cid)
            times.append(log_time)
            offsets.append(pos)
            events.append((cid, data[22:]))
        elif op in (OP_SCHEMA, OP_CHANNEL):
            defined.append((op, data))
    for op, data in defined:                 # only once the whole chunk checked out
        w.learn(op, data)
    comp_len, = struct.unpack_from("<I", body, 28)
    compression = body[32:32 + comp_len].decode("utf-8")
    compressed, = struct.unpack_from("<Q", body, 32 + comp_len)
    ids = w.events_id
    return {"channels": np.array(channels, dtype=np.int64), "times": np.array(times, dtype=np.int64),
            "offsets": np.array(offsets, dtype=np.int64), "events": [e for e in events if e[0] == ids],
            "compression": compression, "compressed": compressed}
