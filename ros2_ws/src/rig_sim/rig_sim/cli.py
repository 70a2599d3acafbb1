"""The rig_sim executable's entry point: takes SIGINT and SIGTERM first, then starts the node.

The node's imports (rclpy, numpy, scipy) take seconds; the signal handlers are installed
before them, so a signal at any time stops the rig cleanly (exit status 0, no traceback).
"""
from __future__ import annotations

import sys
from typing import Optional

from .stopping import stop_on_signals

SUMMARY = ("Emulates the controller of a servo-hydraulic rig on the rig topics (rig/drive, rig/playout_result, "
           "rig/status, rig/force_stream, rig/reset, rig/abort): plays every drive addressed to it through the "
           "chosen rig model, with interlocks. --help starts no rig.")
EPILOG = ("exit status: 0 after a clean stop (SIGINT/SIGTERM); 2 a bad parameter (an unknown one included), a "
          "malformed ROS argument or params file.\n"
          "Example: rig_sim --ros-args -p rig:=linear -r __ns:=/rig_a")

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
        0 after a clean stop or ``--help``, 2 after a bad parameter or argument.
    """
    stop = stop_on_signals()
    from rig_contract.rosargs import split_args, wants_help
    own, _ = split_args((sys.argv if args is None else args)[1:])
    if wants_help(own):
        from rig_contract.rosargs import help_text
        from .node_params import help_rows
        sys.stdout.write(help_text("rig_sim", SUMMARY, help_rows(), "rig_sim", EPILOG))
        sys.stdout.flush()
        return 0
    if own:
        sys.stderr.write(f"rig_sim: error: unknown argument {own[0]!r}: parameters go after --ros-args "
                         "(-p NAME:=VALUE); 'rig_sim --help' lists them\n")
        return 2
    from .node import run   # the heavy imports, after the handlers

    return run(args, stop)
