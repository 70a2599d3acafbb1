"""Time histories too large for one message, in pieces: splitting, publishing, reassembling.

A 24-channel 30-minute drive at 512 Hz is 921 600 x 24 float64 = 177 MB. One rig_msgs/TimeHistory
of that size does cross Fast DDS on one machine (about 2.5 s), but every process on its way
keeps record-sized copies (the message, its serialised payload, a reliable writer's history:
measured 3.7 GB peak in iterate and 2.7 GB in rig_sim for a 24 x 30 min campaign), and across
machines it is one sample of 2 700 UDP fragments. So records above :data:`CHUNK_BYTES` go as
rig_msgs/TimeHistoryChunk pieces of at most that size on their own topics
(:data:`rig_contract.qos.DRIVE_CHUNKS_TOPIC`, :data:`~rig_contract.qos.RESPONSE_CHUNKS_TOPIC`),
published with a bounded window of unacknowledged pieces (:func:`publish_chunks`) and put back
together in any order by :class:`ChunkAssembler`, which refuses inconsistent pieces and names
the missing ones. Smaller records, and every record for a peer that does not subscribe to the
chunk topic, stay one TimeHistory (the contract as before).
"""
from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
from rig_msgs.msg import TimeHistoryChunk
from std_msgs.msg import Header

from .convert import samples_array, time_history_msg

#: records above this many bytes of samples travel in pieces of at most this size
CHUNK_BYTES = 4 * 1024 * 1024
#: pieces published between two waits for every subscriber's acknowledgement
ACK_WINDOW = 8
#: how long one wait for acknowledgements may take, s
ACK_TIMEOUT_S = 30.0
#: a record announced larger than this is refused before anything is allocated for it
MAX_RECORD_BYTES = 16 * 1024 ** 3


class ChunkError(ValueError):
    """A piece that does not fit its record (one line naming the record and the field)."""


def needs_chunks(data: np.ndarray, chunk_bytes: Optional[int] = None) -> bool:
    """Whether a samples x channels record is larger than one message may be (:data:`CHUNK_BYTES`)."""
    shape = np.shape(data)
    return int(shape[0]) * int(shape[1]) * 8 > int(CHUNK_BYTES if chunk_bytes is None else chunk_bytes)


def chunk_rows(channels: int, chunk_bytes: Optional[int] = None) -> int:
    """Samples per piece for ``channels`` float64 channels."""
    size = CHUNK_BYTES if chunk_bytes is None else chunk_bytes
    return max(1, int(size) // (8 * max(1, int(channels))))


def chunk_messages(data: np.ndarray, *, sample_rate: float, names: Sequence[str], units: Sequence[str],
                   kind: str | int, purpose: str | int = "", iteration: int = -1, record_id: str = "",
                   rig_name: str = "", header: Optional[Header] = None, chunk_bytes: Optional[int] = None,
                   deadline_s: float = 0.0, lease_s: float = 0.0) -> Iterator[TimeHistoryChunk]:
    """The pieces of a samples x channels record, made one at a time (the arguments of
    :func:`rig_contract.convert.time_history_msg`)."""
    data = np.asarray(data, dtype=np.float64)
    n = int(data.shape[0])
    rows = chunk_rows(data.shape[1], chunk_bytes)
    count = max(1, math.ceil(n / rows))
    for i in range(count):
        a, b = i * rows, min(n, (i + 1) * rows)
        part = time_history_msg(data[a:b], sample_rate=sample_rate, names=names, units=units, kind=kind,
                                purpose=purpose, iteration=iteration, record_id=record_id, rig_name=rig_name,
                                header=header, deadline_s=deadline_s, lease_s=lease_s)
        yield TimeHistoryChunk(index=i, count=count, first_sample=a, total_samples=n, part=part)


def publish_chunks(publisher: Any, messages: Iterator[TimeHistoryChunk], *, window: int = ACK_WINDOW,
                   ack_timeout_s: float = ACK_TIMEOUT_S) -> tuple[int, bool]:
    """Publish pieces, waiting for every subscriber's acknowledgement after each ``window`` of them.

    With the chunk topics' keep-last depth above the window, no piece is dropped from the
    writer's history before it was acknowledged; memory stays at a window of pieces. Returns
    (pieces published, every wait acknowledged in time).
    """
    from rclpy.duration import Duration
    count, acked = 0, True
    for msg in messages:
        publisher.publish(msg)
        count += 1
        if count % window == 0:
            acked = bool(publisher.wait_for_all_acked(Duration(seconds=ack_timeout_s))) and acked
    if count % window:
        acked = bool(publisher.wait_for_all_acked(Duration(seconds=ack_timeout_s))) and acked
    return count, acked


@dataclass
class Assembled:
    """A record put back together from its pieces (the TimeHistory fields and its samples)."""

    record_id: str
    rig_name: str
    kind: int
    purpose: int
    iteration: int
    sample_rate: float
    names: list[str]
    units: list[str]
    header: Header
    data: np.ndarray        # samples x channels float64
    deadline_s: float = 0.0  # a drive's deadline and lease, as its first piece gave them
    lease_s: float = 0.0

    def message(self, with_samples: bool = True) -> Any:
        """The record as one rig_msgs/TimeHistory (without samples: names and units only)."""
        from rig_msgs.msg import Channel, TimeHistory
        if with_samples:
            return time_history_msg(self.data, sample_rate=self.sample_rate, names=self.names, units=self.units,
                                    kind=self.kind, purpose=self.purpose, iteration=self.iteration,
                                    record_id=self.record_id, rig_name=self.rig_name, header=self.header,
                                    deadline_s=self.deadline_s, lease_s=self.lease_s)
        return TimeHistory(header=self.header, id=self.record_id, rig_name=self.rig_name, kind=self.kind,
                           purpose=self.purpose, iteration=self.iteration, sample_rate=self.sample_rate,
                           channels=[Channel(name=n, unit=u) for n, u in zip(self.names, self.units)],
                           deadline_s=self.deadline_s, lease_s=self.lease_s)


class _Partial:
    """A record whose pieces are arriving."""

    def __init__(self, msg: TimeHistoryChunk) -> None:
        part = msg.part
        self.count, self.total = int(msg.count), int(msg.total_samples)
        self.names = [str(c.name) for c in part.channels]
        self.units = [str(c.unit) for c in part.channels]
        self.meta = (str(part.rig_name), int(part.kind), int(part.purpose), int(part.iteration),
                     float(part.sample_rate))
        self.header = part.header
        self.times = (float(getattr(part, "deadline_s", 0.0)), float(getattr(part, "lease_s", 0.0)))
        self.data = np.empty((self.total, len(self.names)))
        self.starts: dict[int, tuple[int, int]] = {}
        self.rows = 0
        self.started = self.touched = time.monotonic()

    def missing(self) -> list[int]:
        return [i for i in range(self.count) if i not in self.starts]


class ChunkAssembler:
    """Reassembles TimeHistoryChunk pieces by record id, in any order.

    :meth:`add` returns the :class:`Assembled` record when its last piece arrives, None before,
    and raises :class:`ChunkError` for a piece that contradicts its record (the partial record
    is dropped). At most ``max_pending`` records are held partially; a new one beyond that
    drops the oldest (named in :attr:`dropped`). :meth:`missing` and :meth:`stale` say what
    has not arrived.
    """

    def __init__(self, max_pending: int = 2) -> None:
        self.max_pending = max(1, int(max_pending))
        self._partial: "OrderedDict[str, _Partial]" = OrderedDict()
        self.dropped: list[str] = []

    def add(self, msg: TimeHistoryChunk) -> Optional[Assembled]:
        rid = str(msg.part.id)
        p = self._partial.get(rid)
        try:
            if p is None:
                p = self._start(rid, msg)
            return self._put(rid, p, msg)
        except ChunkError:
            self._partial.pop(rid, None)
            raise

    def _start(self, rid: str, msg: TimeHistoryChunk) -> _Partial:
        if int(msg.count) < 1 or int(msg.total_samples) < 0:
            raise ChunkError(f"record {rid!r}: count {msg.count} and total_samples {msg.total_samples}: "
                             "a record has at least one piece")
        size = int(msg.total_samples) * len(msg.part.channels) * 8
        if size > MAX_RECORD_BYTES:
            raise ChunkError(f"record {rid!r}: total_samples {msg.total_samples} x {len(msg.part.channels)} channels "
                             f"is {size / 1e9:.1f} GB, more than the {MAX_RECORD_BYTES / 1e9:.0f} GB a record may be")
        p = _Partial(msg)
        self._partial[rid] = p
        while len(self._partial) > self.max_pending:
            old, _ = self._partial.popitem(last=False)
            self.dropped.append(old)
        return p

    def _put(self, rid: str, p: _Partial, msg: TimeHistoryChunk) -> Optional[Assembled]:
        part = msg.part
        index, first = int(msg.index), int(msg.first_sample)
        cols = [samples_array(c.samples) for c in part.channels]
        rows = cols[0].size if cols else 0
        _check(rid, p, msg, index, first, rows, cols)
        if index in p.starts:
            if p.starts[index] != (first, rows):
                raise ChunkError(f"record {rid!r}: piece {index} repeated with samples {first}+{rows}, "
                                 f"first seen with {p.starts[index][0]}+{p.starts[index][1]}")
            return None                                    # a repeated piece (a retry): already in
        for j, col in enumerate(cols):
            p.data[first:first + rows, j] = col
        p.starts[index] = (first, rows)
        p.rows += rows
        p.touched = time.monotonic()
        if len(p.starts) < p.count:
            return None
        del self._partial[rid]
        if p.rows != p.total:
            raise ChunkError(f"record {rid!r}: its {p.count} pieces hold {p.rows} samples, not total_samples "
                             f"{p.total}")
        rig_name, kind, purpose, iteration, rate = p.meta
        return Assembled(rid, rig_name, kind, purpose, iteration, rate, p.names, p.units, p.header, p.data,
                         *p.times)

    def missing(self, record_id: str) -> Optional[list[int]]:
        """The pieces of ``record_id`` not yet arrived (None: no piece of it arrived)."""
        p = self._partial.get(record_id)
        return p.missing() if p is not None else None

    def describe_missing(self, record_id: str) -> str:
        """One phrase for an error: which pieces of ``record_id`` are missing."""
        p = self._partial.get(record_id)
        if p is None:
            return "no piece arrived"
        miss = p.missing()
        shown = ", ".join(str(i) for i in miss[:8]) + (", ..." if len(miss) > 8 else "")
        return f"pieces {shown} of {p.count} missing ({len(miss)} of {p.count})"

    def stale(self, idle_s: float) -> list[str]:
        """Records no piece of which arrived for ``idle_s``."""
        now = time.monotonic()
        return [rid for rid, p in self._partial.items() if now - p.touched > idle_s]

    def discard(self, record_id: str) -> None:
        self._partial.pop(record_id, None)


def _check(rid: str, p: _Partial, msg: TimeHistoryChunk, index: int, first: int, rows: int,
           cols: list[np.ndarray]) -> None:
    """ChunkError if a piece contradicts the record its first piece described."""
    part = msg.part
    if int(msg.count) != p.count or int(msg.total_samples) != p.total:
        raise ChunkError(f"record {rid!r}: piece {index} says {msg.count} pieces of {msg.total_samples} samples, "
                         f"the first said {p.count} of {p.total}")
    if not 0 <= index < p.count:
        raise ChunkError(f"record {rid!r}: piece index {index} outside 0..{p.count - 1}")
    names = [str(c.name) for c in part.channels]
    if names != p.names or [str(c.unit) for c in part.channels] != p.units:
        raise ChunkError(f"record {rid!r}: piece {index} has channels {names}, the first had {p.names}")
    if (str(part.rig_name), int(part.kind), int(part.purpose), int(part.iteration),
            float(part.sample_rate)) != p.meta:
        raise ChunkError(f"record {rid!r}: piece {index} differs from the first in rig_name, kind, purpose, "
                         "iteration or sample_rate")
    if any(c.size != rows for c in cols):
        raise ChunkError(f"record {rid!r}: piece {index} has channels of unequal lengths")
    if first < 0 or first + rows > p.total:
        raise ChunkError(f"record {rid!r}: piece {index} holds samples {first}..{first + rows}, beyond "
                         f"total_samples {p.total}")


class PieceBox:
    """Records in pieces received on an executor thread and waited for on another.

    :meth:`add` (a subscription callback) takes the pieces of records whose id starts with
    ``prefix``; :meth:`wait` returns a record once complete, None when no new piece of it
    arrived for ``idle_s``, and raises :class:`ChunkError` for pieces that contradicted each other.
    """

    def __init__(self, prefix: str = "") -> None:
        import threading
        self.prefix = prefix
        self.assembler = ChunkAssembler()
        self._done: dict[str, Assembled] = {}
        self._errors: dict[str, str] = {}
        self._cond = threading.Condition()

    def add(self, msg: TimeHistoryChunk) -> None:
        rid = str(msg.part.id)
        if not rid.startswith(self.prefix):
            return
        with self._cond:
            try:
                whole = self.assembler.add(msg)
            except ChunkError as exc:
                self._errors[rid] = str(exc)
                whole = None
            if whole is not None:
                self._done[rid] = whole
            self._cond.notify_all()

    def wait(self, record_id: str, idle_s: float, stop: Any = None) -> Optional[Assembled]:
        """The reassembled record, or None after ``idle_s`` without a new piece (or when ``stop()``)."""
        last, seen = time.monotonic(), None
        with self._cond:
            while record_id not in self._done:
                if record_id in self._errors:
                    raise ChunkError(self._errors.pop(record_id))
                missing = self.assembler.missing(record_id)
                if missing != seen:
                    seen, last = missing, time.monotonic()
                if time.monotonic() - last > idle_s or (stop is not None and stop()):
                    return None
                self._cond.wait(0.1)
            return self._done.pop(record_id)

    def describe_missing(self, record_id: str) -> str:
        with self._cond:
            return self.assembler.describe_missing(record_id)
