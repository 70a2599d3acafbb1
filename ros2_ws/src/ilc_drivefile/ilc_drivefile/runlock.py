"""The lock that makes one process the owner of a run directory (``<run>/.lock``).

``iterate`` takes it when it makes a run directory or before it reads one to resume it, and
``runs recover`` before it rewrites a record there; a second process is refused with one line
naming the holder's pid and host. The lock is an ``fcntl.flock`` on the lock file, so the
kernel releases it when the holder ends in any way (kill -9 included): a lock file left behind
is never a stale lock, only the name of its last holder. The file is opened without following
a symbolic link.
"""
from __future__ import annotations

import errno
import fcntl
import os
import socket
from pathlib import Path
from typing import Optional

LOCK_NAME = ".lock"


class RunLocked(Exception):
    """The run directory is owned by another process; ``str()`` is one line naming it."""


class LockError(OSError):
    """The lock file cannot be opened or written (one line naming it and the reason)."""

    def __init__(self, path: Path, reason: str, err: int = errno.EIO) -> None:
        super().__init__(err, f"{path}: {reason}")
        self.path, self.reason = path, reason

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


def _open(path: Path) -> int:
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise LockError(path, "is a symbolic link; a run directory's lock must be its own file", exc.errno) from None
        raise LockError(path, f"cannot open the run directory's lock: {exc.strerror or exc}", exc.errno) from None


def holder(path: Path) -> str:
    """Who holds (or last held) the lock, as its file says: ``pid 123 on host lab-pc``."""
    try:
        with open(path, "rb") as fh:
            words = fh.read(256).decode("utf-8", "replace").split()
    except OSError:
        words = []
    if len(words) >= 2 and words[0].isdigit():
        return f"pid {words[0]} on host {words[1]}"
    return "another process (it has not written its name yet)"


class RunLock:
    """An exclusive lock on a run directory, held until :meth:`release` or the process ends."""

    def __init__(self, run: Path, fd: int) -> None:
        self.run = Path(run)
        self.path = self.run / LOCK_NAME
        self._fd: Optional[int] = fd

    @classmethod
    def acquire(cls, run: str | os.PathLike[str]) -> "RunLock":
        """Take the lock of ``run`` now (no waiting); RunLocked naming the holder if another process
        has it, LockError if the lock file cannot be used."""
        run = Path(run)
        path = run / LOCK_NAME
        fd = _open(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunLocked(f"{run}: the run directory is in use by {holder(path)} (it holds {path})") from None
            raise LockError(path, f"cannot lock it: {exc.strerror or exc}", exc.errno) from None
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode("utf-8"))
        except OSError as exc:
            os.close(fd)
            raise LockError(path, f"cannot write the holder into it: {exc.strerror or exc}", exc.errno) from None
        return cls(run, fd)

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Give the lock up (idempotent; the holder's name stays in the file)."""
        if self._fd is not None:
            try:
                os.close(self._fd)
            finally:
                self._fd = None


def is_locked(run: str | os.PathLike[str]) -> bool:
    """Whether another process holds the lock of ``run`` now (False when it has no lock file)."""
    path = Path(run) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False
