"""Stopping on SIGINT and SIGTERM: handlers that set an event instead of raising.

rclpy's own handlers are not installed (``SignalHandlerOptions.NO``): the node aborts the
playout in flight, answers it, and shuts down when the event is set.
"""
from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Optional

__all__ = ["stop_on_signals"]


def stop_on_signals() -> threading.Event:
    """Install SIGINT and SIGTERM handlers that set the returned event (instead of raising).

    Returns
    -------
    threading.Event
        Set once either signal arrives.
    """
    stop = threading.Event()

    def handler(_signum: int, _frame: Optional[FrameType]) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop
