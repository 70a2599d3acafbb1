"""The record's writer thread: owns the MCAP file, registers channels, groups messages in chunks.

Everything that touches the file runs on one background thread, fed by a FIFO of jobs, so the
campaign's thread and ROS callback threads only queue work. Playouts (the bulky jobs) take a
slot of a bounded semaphore before they are queued: at most ``max_playouts`` wait at a time
and the campaign waits for a slot when the writer falls that far behind. A failure of the
file (disk full, permission) is kept in :attr:`RecordWorker.error`; later jobs are dropped
so the campaign is never stopped by its record.

The thread runs at the lowest CPU priority (``nice`` 19 on Linux, where a thread has its own
nice value): it takes a core only when the campaign's update does not, and on a real rig it
has the whole next playout to catch up.
"""
from __future__ import annotations

import errno
import os
import queue
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Optional

import numpy as np

from ..core.atomic import OutputError
from .mcapfile import Buffer, Entry, McapFile, message_entry, pack_messages, rows_entry
from .schema import SCHEMA_ENCODING, message_definition
from .topics import MESSAGE_ENCODING, PROFILE, TOPICS

SMALL_CHUNK_BYTES = 1 << 20      # pending small messages are written once they reach this
ROWS_CHUNK_BYTES = 4 << 20       # frames are split into chunks of about this (uncompressed)
_STOP = object()


class _Barrier:
    """A job that only tells its waiter every job queued before it has been handled."""

    def __init__(self, done: threading.Event) -> None:
        self.done = done

    def __call__(self, worker: "RecordWorker") -> None:
        self.done.set()


def qos_metadata(profile_name: str) -> dict[str, str]:
    """Channel metadata ``offered_qos_profiles`` of a :mod:`rig_contract.qos` profile."""
    from rig_contract import qos
    return {"offered_qos_profiles": qos.qos_yaml(getattr(qos, profile_name))}


class RecordWorker:
    """The writer thread and the file it owns (see the module docstring)."""

    def __init__(self, path: str | os.PathLike, *, library: str, compression_level: int = 3, fsync: bool = True,
                 max_playouts: int = 2, nice: int = 19, append: bool = False) -> None:
        try:
            self.file = McapFile(path, profile=PROFILE, library=library, compression_level=compression_level,
                                 fsync=fsync, append=append)
        except OSError as exc:
            why = "is a symbolic link; the record is written only to a file of its own" \
                if exc.errno == errno.ELOOP else exc.strerror or str(exc)
            raise OutputError(path, why, exc.errno) from None
        except ValueError as exc:   # append: the file is not a complete MCAP
            raise OutputError(path, f"cannot continue the record: {exc}") from None
        self.path = os.fspath(path)
        self.error: Optional[OutputError] = None
        self.counts: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        if append:   # take up the channels, schemas and sequence numbers of the file
            self._schemas = {s.name: sid for sid, s in self.file.schemas.items()}
            self._channels = {c.topic: cid for cid, c in self.file.channels.items()}
            self._seq = dict(self.file.counts)
            self.counts = {self.file.channels[c].topic: n for c, n in self.file.counts.items() if c in self.file.channels}
        self._small: list[Entry] = []
        self._small_bytes = 0
        self._jobs: "queue.Queue[Any]" = queue.Queue()
        self._slots = threading.BoundedSemaphore(max(1, int(max_playouts)))
        self._nice = int(nice)
        self._thread = threading.Thread(target=self._run, name="campaign-record", daemon=True)
        self._thread.start()

    # -- the campaign side ----------------------------------------------------------------
    def submit(self, job: Callable[["RecordWorker"], None], slot: bool = False) -> None:
        """Queue a job (run on the writer thread, in order); ``slot``: it holds a playout slot
        taken with :meth:`reserve_playout`, given back once it is written."""
        if self.error is None:
            self._jobs.put((job, slot))
        elif slot:
            self._slots.release()

    def reserve_playout(self) -> None:
        """Take a playout slot: waits while ``max_playouts`` bulky jobs are already queued."""
        self._slots.acquire()

    def drain(self, timeout: Optional[float] = None) -> bool:
        """Wait until every job queued so far is written; False on timeout."""
        done = threading.Event()
        self._jobs.put((_Barrier(done), False))
        return done.wait(timeout)

    def close(self) -> None:
        """Write what is queued, end the file with its summary and close it."""
        if self._thread.is_alive():
            self._jobs.put(_STOP)
            self._thread.join()
        try:
            self.file.close()
        except OSError as exc:
            self._fail(exc)

    # -- the writer thread ----------------------------------------------------------------
    def _run(self) -> None:
        if self._nice:
            try:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self._nice)
            except (AttributeError, OSError):   # not Linux, or not allowed: normal priority
                pass
        while True:
            item = self._jobs.get()
            if item is _STOP:
                break
            job, slot = item
            try:
                if self.error is None or isinstance(job, _Barrier):   # a barrier answers even after a failure
                    job(self)
            except Exception as exc:  # the record must never stop the campaign: keep the reason
                self._fail(exc)
            finally:
                if slot:
                    self._slots.release()
        if self.error is None:
            try:
                self.flush_small()
            except Exception as exc:
                self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        if self.error is None:
            if isinstance(exc, OutputError):
                self.error = exc
            elif isinstance(exc, OSError):
                self.error = OutputError(self.path, exc.strerror or str(exc), exc.errno)
            else:
                self.error = OutputError(self.path, f"{type(exc).__name__}: {exc}")

    # -- writing (writer thread only) -------------------------------------------------------
    def channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            type_name, qos_name = TOPICS[topic]
            sid = self._schemas.get(type_name)
            if sid is None:
                sid = self.file.add_schema(type_name, SCHEMA_ENCODING, message_definition(type_name).encode("utf-8"))
                self._schemas[type_name] = sid
            cid = self.file.add_channel(topic, MESSAGE_ENCODING, sid, qos_metadata(qos_name))
            self._channels[topic] = cid
        return cid

    def _next_seq(self, cid: int, n: int = 1) -> int:
        seq = self._seq.get(cid, 0)
        self._seq[cid] = seq + n
        return seq

    def _counted(self, topic: str, n: int = 1) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + n

    def add_small(self, topic: str, log_ns: int, data: bytes) -> None:
        """A small message, written with the next chunk (at the latest at the next flush)."""
        cid = self.channel(topic)
        self._small.append(message_entry(cid, self._next_seq(cid), int(log_ns), len(data), [data]))
        self._small_bytes += len(data)
        self._counted(topic)
        if self._small_bytes >= SMALL_CHUNK_BYTES:
            self.flush_small()

    def flush_small(self) -> None:
        if self._small:
            entries, self._small, self._small_bytes = self._small, [], 0
            self.file.write_chunk(entries)

    def add_big(self, topic: str, log_ns: int, size: int, buffers: Iterable[Buffer]) -> None:
        """A large message in a chunk of its own, streamed from ``buffers``."""
        cid = self.channel(topic)
        self.file.write_chunk([message_entry(cid, self._next_seq(cid), int(log_ns), size, buffers)])
        self._counted(topic)

    def add_rows(self, signals: Sequence[tuple[str, np.ndarray]], log_ns: np.ndarray) -> None:
        """Equally shaped messages of several topics at the same stamps (``signals``: topic and
        a (messages x bytes) array each), interleaved by time, in chunks of ~ROWS_CHUNK_BYTES."""
        if not signals or len(log_ns) == 0:
            return
        cids = [self.channel(topic) for topic, _ in signals]
        records = [pack_messages(cid, self._next_seq(cid, len(log_ns)), log_ns, data)
                   for cid, (_, data) in zip(cids, signals)]
        width = sum(r.shape[1] for r in records)
        step = max(1, ROWS_CHUNK_BYTES // width)
        for i in range(0, len(log_ns), step):
            self.file.write_chunk([rows_entry([r[i:i + step] for r in records], cids, log_ns[i:i + step])])
        for topic, _ in signals:
            self._counted(topic, len(log_ns))

    def checkpoint(self) -> None:
        """Write the pending small messages, end the file with a summary and fsync."""
        self.flush_small()
        self.file.checkpoint()
