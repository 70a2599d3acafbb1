"""The run directory ``<output_dir>/<stamp>/``: the one owner of every output of a run.

Files are written atomically (:mod:`ilc_drivefile.core.atomic`: temporary file, fsync,
rename), in the order that keeps what matters: the final drive first, then the record, the
report and the layout, and ``summary.json`` last — its presence means a complete run. The
directory is made only when every check has passed; ``latest`` then points at it.
"""
from __future__ import annotations

import datetime as _dt
import errno
import json
import os
from pathlib import Path
from typing import Any, Iterable, Optional

from .core.atomic import OutputError, atomic_write_bytes, atomic_write_text
from .core.files import write_time_history
from .core.records import TimeHistory
from .runlock import LOCK_NAME, RunLock
from .summary import plain

SUMMARY = "summary.json"
LAYOUT = "foxglove_layout.json"
MCAP = "campaign.mcap"
CHECKPOINT = "checkpoint.npz"
FRF_FILE = "frf.npz"
LATEST = "latest"


def check_latest(root: Path) -> None:
    """OutputError unless ``root/latest`` is absent or a symbolic link (a dangling one included):
    a file or a directory of that name is the user's, never replaced."""
    latest = root / LATEST
    if latest.is_symlink() or not os.path.lexists(latest):
        return
    what = "a directory" if latest.is_dir() else "a file"
    raise OutputError(latest, f"is {what}, not the link to the newest run that iterate keeps there; "
                      "move it away or choose another output_dir", errno.EEXIST)


def check_output_dir(output_dir: str | os.PathLike[str]) -> Path:
    """OutputError unless ``output_dir`` is (or can be made as) a writable directory whose ``latest``
    can be pointed at a new run; nothing is made."""
    root = Path(output_dir)
    probe = root
    while not probe.exists():
        if probe.is_symlink():
            raise OutputError(root, f"{probe} is a dangling link")
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(root, f"{probe} is not a directory", errno.ENOTDIR)
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(root, f"{probe} is not writable", errno.EACCES)
    check_latest(root)
    return root


class RunDirectory:
    """A run's directory and what has been written into it (``outputs``, in order)."""

    def __init__(self, path: Path, lock: Optional[RunLock] = None) -> None:
        self.path = Path(path)
        self.lock = lock                         # this process's ownership of the directory
        self.outputs: list[str] = []
        self.clip_reports: dict[str, str] = {}   # drive file -> what its SHORT_INTEGER storage clipped

    @classmethod
    def create(cls, output_dir: str | os.PathLike[str]) -> "RunDirectory":
        """Make ``output_dir/<UTC stamp>`` (unique), take its lock, point ``output_dir/latest`` at it.

        On any failure nothing is left behind: no run directory, no temporary link."""
        root = check_output_dir(output_dir)
        run: Optional[Path] = None
        lock: Optional[RunLock] = None
        try:
            root.mkdir(parents=True, exist_ok=True)
            stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
            run, i = root / stamp, 1
            while True:
                try:
                    run.mkdir()
                    break
                except FileExistsError:
                    i += 1
                    run = root / f"{stamp}-{i}"
            lock = RunLock.acquire(run)
            cls._point_latest(root, run)
        except Exception as exc:
            _undo_create(run, lock)
            if isinstance(exc, OutputError):
                raise
            if isinstance(exc, OSError):
                raise OutputError(root, exc.strerror or str(exc), exc.errno) from None
            raise OutputError(root, str(exc)) from None
        return cls(run, lock)

    @classmethod
    def reopen(cls, path: str | os.PathLike[str], lock: Optional[RunLock] = None) -> "RunDirectory":
        """An existing run directory, to continue a campaign in it (``lock``: this process's, taken
        before the directory was read). The files its summary.json lists are kept as outputs; the
        summary itself stays until the continued campaign writes its own over it."""
        run = cls(Path(path), lock)
        summary = run.file(SUMMARY)
        try:
            if summary.exists():
                listed = json.loads(summary.read_text(encoding="utf-8")).get("outputs", [])
                run.outputs = [str(n) for n in listed if n != SUMMARY and run.file(str(n)).exists()]
        except (OSError, ValueError, AttributeError) as exc:
            raise OutputError(summary, f"cannot reopen the run: {getattr(exc, 'strerror', None) or exc}") from None
        return run

    @staticmethod
    def _point_latest(root: Path, run: Path) -> None:
        latest = root / LATEST
        check_latest(root)
        tmp = root / f".latest-{os.getpid()}"
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(run.name)
        try:
            os.replace(tmp, latest)      # a directory put there since the check is not replaced (EISDIR)
        except BaseException:
            try:
                tmp.unlink()
            except OSError:
                pass
            raise

    def release(self) -> None:
        """Give up the run directory's lock (the process's end does it too)."""
        if self.lock is not None:
            self.lock.release()

    def file(self, name: str) -> Path:
        return self.path / name

    def _written(self, name: str) -> None:
        if name not in self.outputs:
            self.outputs.append(name)

    def write_bytes(self, name: str, data: bytes) -> None:
        atomic_write_bytes(self.file(name), data)
        self._written(name)

    def write_text(self, name: str, text: str) -> None:
        atomic_write_text(self.file(name), text)
        self._written(name)

    def write_json(self, name: str, payload: Any) -> None:
        self.write_text(name, json.dumps(plain(payload), indent=2, allow_nan=False) + "\n")

    def write_drive(self, stem: str, drive: TimeHistory, suffixes: Iterable[str] = (".drv", ".csv"),
                    **rpc_options: Any) -> list[str]:
        """The drive as RPC III (``.drv``, TIME_TYPE DRIVE) and CSV; returns the names written.

        ``rpc_options`` go to the RPC III writer (e.g. ``data_type="SHORT_INTEGER"``,
        ``full_scale``); what a SHORT_INTEGER file had to clip is kept in ``clip_reports``.
        """
        names = []
        for suffix in suffixes:
            name = f"{stem}{suffix}"
            report = write_time_history(self.file(name), drive, **(rpc_options if suffix != ".csv" else {}))
            if report is not None and report.over:
                self.clip_reports[name] = report.summary()
            self._written(name)
            names.append(name)
        return names

    def write_summary(self, payload: dict[str, Any]) -> None:
        """summary.json, written last: it lists every output written before it."""
        self.write_json(SUMMARY, {**payload, "outputs": list(self.outputs)})

    def remove_temporaries(self) -> None:
        """Remove temporary files a failed write may have left (``.name.*.tmp``)."""
        for p in self.path.glob(".*.tmp"):
            try:
                p.unlink()
            except OSError:
                pass


def _undo_create(run: Optional[Path], lock: Optional[RunLock]) -> None:
    """Remove a run directory that :meth:`RunDirectory.create` made but could not finish (its lock
    file is all it holds)."""
    if run is None:
        return
    try:
        (run / LOCK_NAME).unlink()
    except OSError:
        pass
    if lock is not None:
        lock.release()
    try:
        run.rmdir()
    except OSError:
        pass
