"""Watching the rig while a drive is in flight, ROS-free: its heartbeat, and when to resend.

:class:`Heartbeat` -- the arrival times of the rig's status messages and whether it is still
alive (silent for three status periods, at least a second, while the client listened; the
client's own stalls excused). :class:`InFlight` -- one drive waited for: a rig whose status
carries another instance id than when the drive was sent has restarted (its controller lost the
drive), and a rig that reports idle for more than two status periods while the drive is in
flight never got it or lost it; either way the drive is sent again at once, with the same id (a
rig answers an id it has played from its retry cache, so nothing is played twice).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional

#: heartbeat periods of silence after which the rig is dead
SILENT_PERIODS = 3.0
#: and at least this long, s: a fast heartbeat (0.1-0.2 s) is late by more than three periods
#: whenever the ILC process is busy for a moment (an update, a record write, a loaded machine)
SILENT_MIN_S = 1.0
#: a gap longer than this between two of the client's own liveness checks (polled every 0.1 s)
#: means this process stalled (swapping, a stolen CPU, a call holding the GIL); the excess is not
#: counted as the rig's silence, since the rig's statuses of that time wait unread in our queue
#: (a CI run once saw "silent for 3.0 s" with a 1 s limit: the check itself had not run for 2 s)
CLIENT_STALL_S = 0.5
#: a rig that restarted and reports idle this long after the drive was resent to it did not get it
#: (the resend went out before the new rig's drive subscription was discovered): resent again, s
RESTART_RECHECK_S = 1.0
#: resends of one drive at most (beyond, the response timeout decides)
MAX_RESENDS = 5
#: how often the client renews its lease on the drive in flight (rig/playout_lease), s
LEASE_PERIOD_S = 0.5


def lease_for(period: float) -> float:
    """The lease a drive carries: how long a rig may go without a renewal before it ramps the drive
    down, s. The client renews every LEASE_PERIOD_S while the rig's status keeps coming, and stops
    at the latest three periods of silence later (its dead verdict), so this outlasts both."""
    return max(5.0, SILENT_PERIODS * float(period) + 2.0)


def fresh(heartbeat: "Heartbeat", now: Optional[float] = None) -> bool:
    """Whether the rig's status is recent enough to renew the lease (one and a half periods, at
    least SILENT_MIN_S): the lease says "I hear you and I still wait"."""
    return heartbeat.last is not None and heartbeat.silent_for(now) <= max(1.5 * heartbeat.period, SILENT_MIN_S)


class Heartbeat:
    """Arrival times of one rig's status messages, and whether it is still alive."""

    def __init__(self) -> None:
        self.last: Optional[float] = None
        self.intervals: list[float] = []
        self.stated_period = 0.0
        self.since: Optional[float] = None     # when the current wait began (listen())
        self.checked: Optional[float] = None   # when dead() last ran
        self.excused = 0.0                     # this process's own stalls in the current wait, s

    def beat(self, stated_period: float, now: Optional[float] = None) -> None:
        """A status arrived (``now``: its arrival time, default the monotonic clock's now)."""
        now = time.monotonic() if now is None else now
        if self.last is not None:
            self.intervals = (self.intervals + [now - self.last])[-8:]
        self.last = now
        self.stated_period = float(stated_period) if stated_period and stated_period > 0 else 0.0

    @property
    def period(self) -> float:
        """The period the rig states, else the longest recent interval and at least 1 s.

        (A rig also publishes its status on every change of state, so short intervals say
        nothing about the heartbeat.)
        """
        if self.stated_period > 0:
            return self.stated_period
        return max([1.0] + self.intervals)

    def silent_for(self, now: Optional[float] = None) -> float:
        """Seconds since the last status (less this process's excused stalls)."""
        return 0.0 if self.last is None else (time.monotonic() if now is None else now) - self.last

    def limit(self) -> float:
        """Silence after which the rig is dead, s: three periods, at least ``SILENT_MIN_S``."""
        return max(SILENT_PERIODS * self.period, SILENT_MIN_S)

    def listen(self, now: Optional[float] = None) -> None:
        """A wait for the rig begins: :meth:`dead` is polled from here on."""
        self.since = self.checked = time.monotonic() if now is None else now
        self.excused = 0.0

    def dead(self, now: Optional[float] = None) -> bool:
        """Whether the rig has been silent for longer than :meth:`limit` while we listened.

        A gap of more than ``CLIENT_STALL_S`` since the previous call (or :meth:`listen`) is this
        process's own stall, not the rig's silence: its excess moves the last status forward (the
        statuses sent meanwhile are still queued for the executor), and no verdict is given before
        ``CLIENT_STALL_S`` of listening. A rig that really died is still found, ``limit()`` after
        the stall.
        """
        now = time.monotonic() if now is None else now
        if self.since is not None and now - self.since < CLIENT_STALL_S:
            self.checked = now
            return False
        if self.checked is not None and self.last is not None:
            stall = now - self.checked - CLIENT_STALL_S
            if stall > 0:
                self.last = min(now, self.last + stall)
                self.excused += stall
        self.checked = now
        return self.last is not None and self.silent_for(now) > self.limit()


@dataclass(frozen=True)
class StatusSeen:
    """What one status of the rig said, and when it arrived (time.monotonic())."""

    idle: bool
    drive_id: str
    instance: str
    at: float


class InFlight:
    """One drive the client waits for, and whether (and why) to send it again now."""

    def __init__(self, drive_id: str, instance: str, period: float, now: Optional[float] = None) -> None:
        self.drive_id = drive_id
        self.period = float(period) if period and period > 0 else 1.0
        self.resends = 0
        self._reset(instance, time.monotonic() if now is None else now, restarted=False)

    def _reset(self, instance: str, now: float, restarted: bool) -> None:
        self.instance = instance            # the rig's instance when the drive was (last) sent
        self.sent_at = now
        self.restarted = restarted          # the last send went to a rig just restarted
        self.idle_since: Optional[float] = None
        self.last: Optional[StatusSeen] = None

    def status(self, st: StatusSeen) -> None:
        """A status of the rig arrived (statuses from before the last send say nothing of it)."""
        if st.at < self.sent_at:
            return
        if st.idle:
            if self.idle_since is None:
                self.idle_since = st.at
        else:
            self.idle_since = None
        self.last = st

    def due(self, now: Optional[float] = None) -> str:
        """Why to send the drive again now ("" = not now)."""
        st = self.last
        if st is None or self.resends >= MAX_RESENDS:
            return ""
        now = time.monotonic() if now is None else now
        if st.instance and self.instance and st.instance != self.instance:
            return f"the rig restarted (instance {self.instance[:8]} -> {st.instance[:8]}) while drive {self.drive_id} was in flight"
        if self.idle_since is None:
            return ""
        if self.restarted and st.at - self.sent_at >= RESTART_RECHECK_S:
            return f"the restarted rig is still idle {st.at - self.sent_at:.1f} s after drive {self.drive_id} was resent"
        if now - self.idle_since > 2.0 * self.period:
            return (f"the rig has reported idle for {now - self.idle_since:.1f} s (over two status periods of "
                    f"{self.period:g} s) while drive {self.drive_id} was in flight")
        return ""

    def resent(self, instance: str, why: str, now: Optional[float] = None) -> None:
        """The drive went out again (to the rig of ``instance``)."""
        self.resends += 1
        restarted = why.startswith("the rig restarted") or (self.restarted and why.startswith("the restarted"))
        self._reset(instance or self.instance, time.monotonic() if now is None else now, restarted)
