"""Console streams that never fail a campaign: a closed stdout or stderr only silences the console.

``iterate | head -1`` closes the pipe after the first line; every later ``print`` then raises
``BrokenPipeError`` (Python ignores SIGPIPE, so EPIPE comes back as an exception). A console line
is not an output of the campaign: :class:`ConsoleStream` drops what cannot be written and stays
silent from then on, so the campaign and every file it writes go on. :func:`reopen_closed_fds`
puts ``/dev/null`` on a standard descriptor that is closed at start-up (``iterate >&-``), so no
file the run opens takes descriptor 1 or 2, where C libraries (the ROS logger, DDS) would write
their console lines into it.

No third-party import here: ``runs`` uses it too.
"""
from __future__ import annotations

import os
from typing import Any, Optional, TextIO


class ConsoleStream:
    """A text stream that swallows the failure of the stream it wraps (EPIPE, EIO, closed).

    Parameters
    ----------
    stream : TextIO or None
        The stream (None: already gone, nothing is written).
    """

    def __init__(self, stream: Optional[TextIO]) -> None:
        self.stream = stream
        self.lost: Optional[str] = None if stream is not None else "no stream"

    def _lose(self, exc: BaseException) -> None:
        """Stop writing; where the stream has a descriptor, point it at /dev/null, so what its
        buffer still holds (flushed at exit) and what C libraries write to it go nowhere quietly
        (the way the Python documentation handles SIGPIPE)."""
        self.lost = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        try:
            fd = self.stream.fileno() if self.stream is not None else -1
        except (OSError, ValueError, AttributeError):
            fd = -1
        if fd >= 0:
            try:
                null = os.open(os.devnull, os.O_WRONLY)
                os.dup2(null, fd)
                os.close(null)
            except OSError:
                pass

    def write(self, text: str) -> int:
        if self.lost is None:
            try:
                assert self.stream is not None
                return self.stream.write(text)
            except (OSError, ValueError) as exc:
                self._lose(exc)
        return len(text)

    def flush(self) -> None:
        if self.lost is None:
            try:
                assert self.stream is not None
                self.stream.flush()
            except (OSError, ValueError) as exc:
                self._lose(exc)

    def isatty(self) -> bool:
        if self.lost is not None:
            return False
        try:
            return bool(self.stream is not None and self.stream.isatty())
        except (OSError, ValueError):
            return False

    def __getattr__(self, name: str) -> Any:   # encoding, errors, fileno ... of the stream itself
        return getattr(self.stream, name)


def console(stream: Optional[TextIO]) -> ConsoleStream:
    """``stream`` as a :class:`ConsoleStream` (itself if it already is one)."""
    return stream if isinstance(stream, ConsoleStream) else ConsoleStream(stream)


def reopen_closed_fds(fds: tuple[int, ...] = (0, 1, 2)) -> list[int]:
    """Put ``/dev/null`` on each of ``fds`` that is not open; returns those it opened."""
    opened = []
    for fd in fds:
        try:
            os.fstat(fd)
        except OSError:
            try:
                null = os.open(os.devnull, os.O_RDWR)
            except OSError:
                continue
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
            opened.append(fd)
    return opened
