"""When a drive has gone stale: its requester gave it up, it is past its deadline, or the rig froze.

A rig must never finish a drive nobody waits for any more (on a real rig that is an unattended
playout). Three things tell it, checked before a drive starts and between its blocks:

* the drive's **deadline** (``TimeHistory.deadline_s``): the requester waits at most that long for
  the answer, counted here from when the drive was received;
* the requester's **lease** (``TimeHistory.lease_s``, renewed on ``rig/playout_lease`` with the
  requester's elapsed time since it sent the drive): silent for longer than ``lease_s`` -- comparing
  its elapsed time with ours since receipt, so leases queued while this process was frozen and
  delivered at once afterwards do not count as fresh -- or revoked (elapsed < 0);
* a **stall** of this process (SIGSTOP, a frozen VM, a debugger): :class:`StallWatch` ticks every
  0.1 s on its own thread, and a gap in its ticks longer than the limit is a stall. The rig's
  status heartbeat stopped for that long, so its client has declared it dead (three status periods)
  and given the drive up. A drive received right after a stall may have arrived during it: its
  receipt counts from the stall's start.

:class:`LeaseBook` and :class:`StallWatch` are ROS-free; :func:`stale_reason` combines them.
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict, deque
from typing import Optional

from .drives import DriveRequest

__all__ = ["StallWatch", "LeaseBook", "stale_reason"]

#: a drive received within this long after a stall ended is taken as received when the stall began, s
AFTER_STALL_S = 1.0


class StallWatch:
    """Notices when this process did not run for longer than ``limit_s`` (its own ticks stop)."""

    def __init__(self, limit_s: float, tick_s: float = 0.1) -> None:
        self.limit_s = float(limit_s)
        self.tick_s = float(tick_s)
        self._lock = threading.Lock()
        self._last = time.monotonic()
        self._stalls: "deque[tuple[float, float]]" = deque(maxlen=32)   # (start, end)
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rig_sim-stallwatch", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._closed.wait(self.tick_s):
            now = time.monotonic()
            with self._lock:
                if now - self._last > self.limit_s:
                    self._stalls.append((self._last, now))
                self._last = now

    def stalled(self, since: float, now: Optional[float] = None) -> float:
        """The longest stall after ``since`` (also one still being noticed: the ticks have not
        resumed yet), s; 0.0 when there was none."""
        now = time.monotonic() if now is None else now
        with self._lock:
            ongoing = now - self._last
            worst = max((end - max(start, since) for start, end in self._stalls if end > since), default=0.0)
        return max(worst, ongoing if ongoing > self.limit_s else 0.0)

    def receipt_time(self, now: Optional[float] = None) -> float:
        """When a drive arriving now may have arrived: the start of a stall that just ended (or is
        ending), else now."""
        now = time.monotonic() if now is None else now
        with self._lock:
            if now - self._last > self.limit_s:
                return self._last
            recent = [start for start, end in self._stalls if now - end <= AFTER_STALL_S]
        return min(recent) if recent else now

    def close(self) -> None:
        self._closed.set()


class LeaseBook:
    """The latest lease (the requester's elapsed time) per drive id, for the last ``size`` drives."""

    def __init__(self, size: int = 64) -> None:
        self._lock = threading.Lock()
        self._elapsed: "OrderedDict[str, float]" = OrderedDict()
        self._size = int(size)

    def renew(self, drive_id: str, elapsed_s: float) -> None:
        """A lease arrived: the requester's seconds since it sent the drive (< 0: it gave it up)."""
        with self._lock:
            old = self._elapsed.get(drive_id)
            if elapsed_s < 0 or old is None or (old >= 0 and elapsed_s > old):
                self._elapsed[drive_id] = float(elapsed_s)
            self._elapsed.move_to_end(drive_id)
            while len(self._elapsed) > self._size:
                self._elapsed.popitem(last=False)

    def elapsed(self, drive_id: str) -> float:
        """The requester's elapsed time of the latest lease (0.0: none yet; < 0: revoked)."""
        with self._lock:
            return self._elapsed.get(drive_id, 0.0)


def stale_reason(req: DriveRequest, leases: LeaseBook, watch: Optional[StallWatch],
                 now: Optional[float] = None) -> str:
    """Why the drive must not start or go on ("" = it may), one phrase."""
    now = time.monotonic() if now is None else now
    received = req.received or now
    if watch is not None:
        stall = watch.stalled(received, now)
        if stall > watch.limit_s:
            return (f"the rig controller stalled for {stall:.1f} s (its requester has given the drive up "
                    "after three silent status periods)")
    age = now - received
    if req.deadline_s > 0 and age > req.deadline_s:
        return f"its deadline passed ({age:.1f} s since it was received, deadline {req.deadline_s:g} s)"
    if req.lease_s > 0:
        elapsed = leases.elapsed(req.drive_id)
        if elapsed < 0:
            return "its requester gave it up (lease revoked)"
        silent = age - elapsed
        if silent > req.lease_s:
            return f"its requester has been silent for {silent:.1f} s (lease {req.lease_s:g} s)"
    return ""
