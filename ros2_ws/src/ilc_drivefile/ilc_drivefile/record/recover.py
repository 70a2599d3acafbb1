"""``runs recover``: a campaign record cut short by a crash made a complete MCAP file again.

A writer killed while writing (SIGKILL, power cut) leaves every chunk it completed, then a
torn tail and no summary or footer; the indexed readers (``mcap.reader.make_reader`` on a
file, Foxglove's fast path) need those. :func:`recover` copies the complete records
verbatim (header, schemas, channels, metadata, every chunk whose size and CRC check out),
writes fresh message indexes for each chunk, then the summary, footer and magic. The
result is written atomically next to the original, and the original is kept as
``<name>.truncated`` (``.truncated.1`` ... if that exists).
"""
from __future__ import annotations

import io
import os
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, ChunkIndex, DataEnd, MetadataIndex, Schema

from ..core.atomic import OutputError, atomic_open
from .mcapfile import MAGIC, SummaryState, record_bytes, summary_bytes, write_message_indexes
from .reader import (OP_CHANNEL, OP_CHUNK, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_METADATA, OP_SCHEMA, RecordError,
                     Status, chunk_records, json_string, scan)

_COPIED = {OP_HEADER, OP_SCHEMA, OP_CHANNEL, OP_METADATA}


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
    while kept.exists():
        kept = path.with_name(f"{path.name}.truncated.{i}")
        i += 1
    return kept


def is_complete(path: str | os.PathLike) -> bool:
    """True when the file ends with a footer (nothing to recover)."""
    st = Status()
    for _ in scan(path, st):
        pass
    return not st.truncated


def recover(path: str | os.PathLike) -> Recovery:
    """Recover ``path`` in place (see the module docstring); RecordError if it is complete or
    not an MCAP file, OutputError if the result cannot be written."""
    path = Path(path)
    if is_complete(path):
        raise RecordError(f"{path}: the record is complete (it has its footer); nothing to recover")
    kept = _kept_name(path)
    rec = Recovery(path=str(path), kept=str(kept))
    try:
        os.link(path, kept)
    except OSError:
        try:
            shutil.copy2(path, kept)
        except OSError as exc:
            raise OutputError(kept, f"cannot keep the original: {exc.strerror or exc}", exc.errno) from None
    try:
        with atomic_open(path) as out:
            _rewrite(kept, out, rec)
    except BaseException:
        os.unlink(kept)
        raise
    rec.bytes_dropped = os.path.getsize(kept) - rec.bytes_kept
    return rec


def _rewrite(source: Path, out, rec: Recovery) -> None:
    st = Status()
    state = SummaryState()
    out.write(MAGIC)
    events_id: Optional[int] = None
    for op, offset, body in scan(source, st):
        if op in _COPIED:
            pos = out.tell()
            raw = struct.pack("<BQ", op, len(body)) + body
            out.write(raw)
            if op == OP_SCHEMA:
                schema = Schema.read(ReadDataStream(io.BytesIO(body)))
                state.schemas[schema.id] = schema
            elif op == OP_CHANNEL:
                channel = Channel.read(ReadDataStream(io.BytesIO(body)))
                state.channels[channel.id] = channel
                events_id = channel.id if channel.topic == "/campaign/events" else events_id
            elif op == OP_METADATA:
                name_len, = struct.unpack_from("<I", body)
                state.metadata_indexes.append(MetadataIndex(offset=pos, length=len(raw),
                                                            name=body[4:4 + name_len].decode("utf-8")))
        elif op == OP_CHUNK:
            try:
                index = _chunk_index(body, events_id)
            except Exception as exc:  # a chunk that does not decompress or check out: the tear
                st.error = f"chunk at byte {offset}: {exc}"
                break
            start = out.tell()
            out.write(struct.pack("<BQ", OP_CHUNK, len(body)) + body)
            end = out.tell()
            channels, times, offsets, last = index["channels"], index["times"], index["offsets"], index["events"]
            offs = write_message_indexes(out, channels, times, offsets)
            t0, t1, size = struct.unpack_from("<QQQ", body)
            state.chunk_indexes.append(ChunkIndex(
                message_start_time=t0, message_end_time=t1, chunk_start_offset=start, chunk_length=end - start,
                message_index_offsets=offs, message_index_length=out.tell() - end, compression=index["compression"],
                compressed_size=index["compressed"], uncompressed_size=size))
            state.count(times, channels)
            rec.chunks += 1
            for cid, data in last:
                if cid == events_id:
                    ev = json_string(data)
                    if isinstance(ev, dict) and ev.get("event") == "playout":
                        rec.last_playout = ev
        elif op == OP_FOOTER:
            break
    rec.reason = st.error
    rec.bytes_kept = out.tell()
    out.write(record_bytes(DataEnd(data_section_crc=0)))
    out.write(summary_bytes(state, out.tell()))
    rec.messages = sum(state.counts.values())
    rec.messages_by_topic = {state.channels[c].topic if c in state.channels else str(c): n
                             for c, n in sorted(state.counts.items())}


def _chunk_index(body: bytes, events_id: Optional[int]) -> dict[str, Any]:
    """Message channels, log times and offsets of a chunk (validated), and its event messages."""
    channels, times, offsets, events = [], [], [], []
    for op, pos, rec in chunk_records(body, validate=True):
        if op == OP_MESSAGE:
            cid, _seq, log_time = struct.unpack_from("<HIQ", rec)
            channels.append(cid)
            times.append(log_time)
            offsets.append(pos)
            if cid == events_id:
                events.append((cid, rec[22:]))
    comp_len, = struct.unpack_from("<I", body, 28)
    compression = body[32:32 + comp_len].decode("utf-8")
    compressed, = struct.unpack_from("<Q", body, 32 + comp_len)
    return {"channels": np.array(channels, dtype=np.int64), "times": np.array(times, dtype=np.int64),
            "offsets": np.array(offsets, dtype=np.int64), "events": events, "compression": compression,
            "compressed": compressed}
