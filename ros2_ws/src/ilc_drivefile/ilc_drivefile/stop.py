"""Stopping a campaign cleanly on SIGINT or SIGTERM: a flag the runner and the rig client poll.

rclpy is initialised without its own signal handlers (it would shut the context down under
the campaign's feet); :meth:`StopRequest.install` takes SIGINT and SIGTERM instead. The first
signal sets the flag (the playout in flight is aborted on the rig, the outputs are written,
iterate exits 130 or 143); a second one of the same kind exits at once.
"""
from __future__ import annotations

import signal
import threading
from typing import Callable, Optional

EXIT_BY_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}


class StopRequest:
    """Set once, by a signal or by hand; callable as the runner's stop check."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.signum: Optional[int] = None
        self.reason = ""
        self._listeners: list[Callable[[], None]] = []

    def __call__(self) -> Optional[str]:
        return self.reason if self._event.is_set() else None

    @property
    def requested(self) -> bool:
        return self._event.is_set()

    def request(self, reason: str, signum: Optional[int] = None) -> None:
        """Ask the campaign to stop; listeners (e.g. the rig client's wait) are woken."""
        if self._event.is_set():
            return
        self.signum, self.reason = signum, reason
        self._event.set()
        for fn in list(self._listeners):
            fn()

    def on_request(self, fn: Callable[[], None]) -> None:
        self._listeners.append(fn)

    def exit_code(self) -> int:
        return EXIT_BY_SIGNAL.get(self.signum, 130) if self.signum is not None else 130

    def install(self) -> None:
        """Take SIGINT and SIGTERM (main thread only)."""
        def handler(signum, _frame) -> None:
            if self._event.is_set() and signum == self.signum:
                raise SystemExit(EXIT_BY_SIGNAL.get(signum, 130))   # asked twice: go now
            self.request(f"stopped by {signal.Signals(signum).name}", signum)
        for sig in EXIT_BY_SIGNAL:
            signal.signal(sig, handler)
