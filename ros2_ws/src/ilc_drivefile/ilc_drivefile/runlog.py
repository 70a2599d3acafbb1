"""The run's log: every diagnostic, iteration line and error through the rclpy logger, so the ROS
log file (and ``/rosout``) hold the whole run, without printing anything twice on the console.

``iterate`` prints its iteration lines on stdout and its error line on stderr itself. Logged as
well through a logger whose console output is on, each would show twice on a terminal. So the
executable starts rcl with ``--disable-stdout-logs`` (unless the command line says otherwise)
and the node's logger is an :class:`EchoLogger`: what the node logs goes to rcl (the log file,
``/rosout``) and is echoed on stderr in rcl's console format, as rcl would have printed it; what
``iterate`` has already printed goes to rcl only (:meth:`EchoLogger.record`).
"""
from __future__ import annotations

import os
import time
from typing import Any, Optional, Sequence, TextIO

#: the ROS arguments that decide the logger's console output themselves
STDOUT_LOG_FLAGS = ("--enable-stdout-logs", "--disable-stdout-logs")


def echo_wanted(ros_args: Sequence[str]) -> bool:
    """Whether iterate should take over the logger's console output (the command line did not decide)."""
    return not any(a in STDOUT_LOG_FLAGS for a in ros_args)


def _format(severity: str, name: str, message: str) -> str:
    """One line in rcl's console format (``RCUTILS_CONSOLE_OUTPUT_FORMAT``, default
    ``[{severity}] [{time}] [{name}]: {message}``)."""
    fmt = os.environ.get("RCUTILS_CONSOLE_OUTPUT_FORMAT") or "[{severity}] [{time}] [{name}]: {message}"
    now = time.time()
    fields = {"severity": severity, "time": f"{now:.9f}", "name": name, "message": message,
              "function_name": "", "file_name": "", "line_number": "0",
              "date_time_with_ms": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(now))
              + f".{int(now * 1000) % 1000:03d}", "time_as_nanoseconds": str(int(now * 1e9))}
    try:
        return fmt.format_map(fields)
    except (KeyError, ValueError, IndexError):
        return f"[{severity}] [{fields['time']}] [{name}]: {message}"


class EchoLogger:
    """An rclpy logger whose messages are also echoed on ``stream`` (when ``echo``).

    Parameters
    ----------
    logger : RcutilsLogger
        The node's logger.
    stream : TextIO, optional
        Where the echo goes (default: the current ``sys.stderr``, through
        :class:`~ilc_drivefile.streams.ConsoleStream`).
    echo : bool
        False: a plain pass-through (rcl prints on the console itself).
    """

    def __init__(self, logger: Any, stream: Optional[TextIO] = None, echo: bool = True) -> None:
        self._logger = logger
        self._stream = stream
        self.echo = echo

    @property
    def name(self) -> str:
        return str(self._logger.name)

    def _out(self, severity: str, message: str) -> None:
        if not self.echo:
            return
        import sys
        from .streams import console
        stream = console(self._stream if self._stream is not None else sys.stderr)
        print(_format(severity, self.name, str(message)), file=stream, flush=True)

    # one line per severity: rclpy keys its per-call-site state on the calling line
    def debug(self, message: str, **kwargs: Any) -> bool:
        logged = bool(self._logger.debug(message, **kwargs))
        if logged:
            self._out("DEBUG", message)
        return logged

    def info(self, message: str, **kwargs: Any) -> bool:
        logged = bool(self._logger.info(message, **kwargs))
        if logged:
            self._out("INFO", message)
        return logged

    def warning(self, message: str, **kwargs: Any) -> bool:
        logged = bool(self._logger.warning(message, **kwargs))
        if logged:
            self._out("WARN", message)
        return logged

    warn = warning

    def error(self, message: str, **kwargs: Any) -> bool:
        logged = bool(self._logger.error(message, **kwargs))
        if logged:
            self._out("ERROR", message)
        return logged

    def fatal(self, message: str, **kwargs: Any) -> bool:
        logged = bool(self._logger.fatal(message, **kwargs))
        if logged:
            self._out("FATAL", message)
        return logged

    def record(self, message: str) -> None:
        """Into the log file and ``/rosout`` only, at INFO: a line iterate printed on stdout already."""
        self._logger.info(message)

    def record_error(self, message: str) -> None:
        """Into the log file and ``/rosout`` only, at ERROR: the error line iterate printed on stderr."""
        self._logger.error(message)

    def get_child(self, name: str) -> "EchoLogger":
        return EchoLogger(self._logger.get_child(name), self._stream, self.echo)

    def __getattr__(self, name: str) -> Any:     # get_effective_level, set_level, is_enabled_for ...
        return getattr(self._logger, name)
