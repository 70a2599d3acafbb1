"""The rig_sim executable's entry point: takes SIGINT and SIGTERM first, then starts the node.

The node's imports (rclpy, numpy, scipy) take seconds; the signal handlers are installed
before them, so a signal at any time stops the rig cleanly (exit status 0, no traceback).
"""
from __future__ import annotations

from typing import Optional

from .stopping import stop_on_signals

__all__ = ["main"]


def main(args: Optional[list[str]] = None) -> int:
    """The ``rig_sim`` executable.

    Parameters
    ----------
    args : list of str, optional
        Command line (default ``sys.argv``).

    Returns
    -------
    int
        0 after a clean stop, 2 after a bad parameter.
    """
    stop = stop_on_signals()
    from .node import run   # the heavy imports, after the handlers

    return run(args, stop)
