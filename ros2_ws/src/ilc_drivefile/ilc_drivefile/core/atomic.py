"""Atomic file output: every file the suite writes goes through here (write, fsync, rename).

A reader never sees a half-written file: the bytes go to a temporary file in the
destination's directory, are flushed and fsync'ed, and the temporary file is renamed over
the destination (:func:`os.replace`); the directory is fsync'ed too, so the rename survives
a power cut. On any error the temporary file is removed and the destination is left as it
was, and the error is an :class:`OutputError` naming the path and the reason in one line.
"""
from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from typing import BinaryIO


class OutputError(OSError):
    """An output could not be written; ``str()`` is one line naming the path and the reason."""

    def __init__(self, path: str | os.PathLike[str], reason: str, err: int | None = None) -> None:
        self.path = os.fspath(path)
        self.reason = reason
        super().__init__(err or errno.EIO, f"{self.path}: {reason}")

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()  # read once at import: os.umask is process-wide and not thread safe


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def fsync_directory(directory: str | os.PathLike[str]) -> None:
    """fsync a directory so that renames in it are durable (a no-op where unsupported)."""
    try:
        fd = os.open(os.fspath(directory), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """Context manager: a binary file whose content replaces ``path`` when the block ends.

    For writers that stream (long records): write to the yielded file; on a normal exit it
    is fsync'ed and renamed over ``path``, on an exception it is removed and ``path`` is
    untouched. The file keeps the mode of the file it replaces (a new one gets 0o666 less
    the umask). OSErrors become :class:`OutputError`.
    """
    target = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(target))
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(target) + ".", suffix=".tmp")
    except OSError as exc:
        raise OutputError(target, f"cannot create a file in {directory}: {_reason(exc)}", exc.errno) from None
    try:
        try:
            mode = os.stat(target).st_mode & 0o7777
        except OSError:
            mode = 0o666 & ~_UMASK
        os.chmod(tmp, mode)
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OutputError):
            raise
        if isinstance(exc, OSError):
            raise OutputError(target, _reason(exc), exc.errno) from None
        raise
    fsync_directory(directory)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_open`)."""
    with atomic_open(path) as fh:
        fh.write(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically (see :func:`atomic_open`)."""
    atomic_write_bytes(path, text.encode("utf-8"))
