"""Time histories (targets, drives, responses), the input error, and what every file reader shares.

This is the bottom of the file layer: :mod:`.rpc3_header`, :mod:`.rpc3`, :mod:`.csv_parse`,
:mod:`.csvio` and :mod:`.files` build on it and it imports none of them.

* :class:`TimeHistory`: equally sampled samples x channels float64 record with names and units;
* :class:`InputError`: bad input, one line ``source: field: problem``;
* :func:`plain`: a number as it should stand in a message (``0.1953125``, ``256``, ``nan``);
* :func:`open_input` / :func:`read_file_bytes`: open or read a file, ``InputError`` if unreadable;
* :func:`snap_sample_rate`: the nominal sample rate behind a rounded sample period;
* :class:`RecordSize` and :func:`check_size`: the length guard (refuse a record too large to hold).
"""
from __future__ import annotations

import contextlib
import math
import os
import stat
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np

#: Rows checked at a time for non-finite values (keeps the temporary mask small).
_CHECK_ROWS = 1 << 16


class InputError(ValueError):
    """Bad input: the message is one line naming the file (or source) and the field.

    Parameters
    ----------
    source : str
        The file (or other source) the input came from.
    field_name : str
        The offending field: a header key, ``line 3 column 'x'``, ``sample_rate``, ...
    problem : str
        What is wrong, one line.
    """

    def __init__(self, source: str, field_name: str, problem: str) -> None:
        self.source = str(source)
        self.field = field_name
        self.problem = problem
        super().__init__(f"{self.source}: {field_name}: {problem}")


def plain(value: float | int | np.floating | np.integer) -> str:
    """A number as it should appear in a message: ``256``, ``204.8``, ``0.1953125``, ``nan``.

    Parameters
    ----------
    value : float or int
        Any real number, numpy scalars included (never printed as ``np.float64(...)``).

    Returns
    -------
    str
        Integral values without a decimal point, others with Python's shortest round-trip repr.
    """
    v = float(value)
    if math.isfinite(v) and v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


def leading_bytes(buf: bytes, count: int = 8) -> str:
    """The first ``count`` bytes of ``buf`` in hex (``"89 50 4e 47 ..."``), for messages.

    Parameters
    ----------
    buf : bytes
        The start of a file.
    count : int
        How many bytes to show.

    Returns
    -------
    str
        Space-separated hex pairs, followed by ``...`` when ``buf`` is longer.
    """
    shown = " ".join(f"{b:02x}" for b in buf[:count])
    return shown + (" ..." if len(buf) > count else "")


def check_regular_file(source: str) -> None:
    """InputError (field ``file``) unless ``source`` is a regular file (or a link to one).

    A FIFO would block a reader for ever, a device such as /dev/zero never ends.
    """
    try:
        mode = os.stat(source).st_mode
    except OSError as exc:
        raise InputError(source, "file", exc.strerror or str(exc)) from None
    if not stat.S_ISREG(mode):
        kind = ("a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode)
                else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "something else")
        raise InputError(source, "file", f"is {kind}, not a regular file")


@contextlib.contextmanager
def open_input(path: str | os.PathLike[str]) -> Iterator[tuple[str, BinaryIO, int]]:
    """Open a file for reading; ``InputError`` (field ``file``) if it cannot be opened.

    Parameters
    ----------
    path : str or path-like
        The file.

    Yields
    ------
    tuple of (str, BinaryIO, int)
        The path as a string (the ``source`` of messages), the open binary file and its size.
    """
    source = os.fspath(path)
    check_regular_file(source)
    try:
        fh = open(source, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise InputError(source, "file", exc.strerror or str(exc)) from None
    with fh:
        try:
            size = os.fstat(fh.fileno()).st_size
        except OSError as exc:
            raise InputError(source, "file", exc.strerror or str(exc)) from None
        yield source, fh, size


def read_file_bytes(path: str | os.PathLike[str]) -> tuple[str, bytes]:
    """The path as a string and the whole file's bytes; ``InputError`` (field ``file``) if unreadable.

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    tuple of (str, bytes)
        The source name and the content.
    """
    with open_input(path) as (source, fh, _):
        try:
            return source, fh.read()
        except OSError as exc:
            raise InputError(source, "file", exc.strerror or str(exc)) from None


def snap_sample_rate(rate: float) -> float:
    """Return ``rate`` rounded to 1 mHz when that changes it by less than 1 ppm.

    Headers store the sample period with limited digits (MTS writes ``DELTA_T`` as e.g.
    ``4.882812E-03``), so 1/DELTA_T is 204.80001 instead of 204.8.  Snapping recovers the
    nominal rate so that comparisons with a rig's rate are exact.

    Parameters
    ----------
    rate : float
        Sample rate computed from a stored period [Hz].

    Returns
    -------
    float
        The snapped (or unchanged) rate.
    """
    snapped = round(rate, 3)
    if snapped > 0 and abs(snapped - rate) <= 1e-6 * rate:
        return float(snapped)
    return float(rate)


@dataclass(frozen=True)
class RecordSize:
    """How large a record is (known from an RPC III header before its data are read).

    Attributes
    ----------
    source : str
        The file, for messages.
    samples, channels : int
        The record's shape.
    sample_rate : float or None
        [Hz]; None when not known (a CSV without time column and without stated rate).
    """

    source: str
    samples: int
    channels: int
    sample_rate: float | None = None

    @property
    def nbytes(self) -> int:
        """Size of the record as float64 samples x channels [bytes]."""
        return self.samples * self.channels * 8

    @property
    def duration(self) -> float | None:
        """Length [s], or None when the sample rate is unknown."""
        return None if not self.sample_rate else self.samples / self.sample_rate


def _megabytes(nbytes: int) -> str:
    return f"{nbytes / 1e6:.4g} MB"


def check_size(size: RecordSize, limit_bytes: int | None) -> None:
    """The length guard: ``InputError`` (field ``length``) if the record exceeds ``limit_bytes``.

    Parameters
    ----------
    size : RecordSize
        The record's size.
    limit_bytes : int or None
        Largest float64 record the caller can hold [bytes]; None: no limit.

    Raises
    ------
    InputError
        One line with the samples, channels, seconds and the limit.
    """
    if limit_bytes is None or size.nbytes <= limit_bytes:
        return
    seconds = "" if size.duration is None else f" ({plain(round(size.duration, 3))} s at {plain(size.sample_rate)} Hz)"
    raise InputError(size.source, "length",
                     f"{size.samples} samples x {size.channels} channel(s){seconds} need "
                     f"{_megabytes(size.nbytes)} as float64, more than the limit of {_megabytes(limit_bytes)}")


def first_non_finite(data: np.ndarray) -> tuple[int, int] | None:
    """Row and column of the first NaN or infinity in a 2-D array (checked in row blocks).

    Parameters
    ----------
    data : numpy.ndarray
        samples x channels.

    Returns
    -------
    tuple of (int, int) or None
        ``(sample, channel)`` of the first non-finite value, None if all are finite.
    """
    for r0 in range(0, data.shape[0], _CHECK_ROWS):
        block = data[r0:r0 + _CHECK_ROWS]
        ok = np.isfinite(block)
        if not ok.all():
            i, c = np.argwhere(~ok)[0]
            return r0 + int(i), int(c)
    return None


@dataclass(frozen=True)
class TimeHistory:
    """Equally sampled multi-channel record: ``data`` is samples x channels, float64.

    Attributes
    ----------
    data : numpy.ndarray
        samples x channels float64 (a 1-D array is one channel); not copied when it is
        already float64.
    sample_rate : float
        [Hz], positive.
    channel_names, units : tuple of str
        One per channel.
    source : str
        Where the record came from (a file name), for messages; not compared.
    """

    data: np.ndarray
    sample_rate: float
    channel_names: tuple[str, ...]
    units: tuple[str, ...]
    source: str = field(default="<memory>", compare=False)

    def __post_init__(self) -> None:
        data = np.asarray(self.data, dtype=np.float64)
        if data.ndim == 1:
            data = data[:, None]
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "channel_names", tuple(str(c) for c in self.channel_names))
        object.__setattr__(self, "units", tuple(str(u) for u in self.units))
        if data.ndim != 2:
            raise InputError(self.source, "data", f"expected samples x channels, got shape {data.shape}")
        try:
            rate_ok = math.isfinite(self.sample_rate) and self.sample_rate > 0
        except TypeError:
            rate_ok = False
        if not rate_ok:
            shown = plain(self.sample_rate) if isinstance(self.sample_rate, (int, float, np.number)) \
                else repr(self.sample_rate)
            raise InputError(self.source, "sample_rate", f"must be a positive number, got {shown}")
        if len(self.channel_names) != data.shape[1]:
            raise InputError(self.source, "channel_names",
                             f"{len(self.channel_names)} names for {data.shape[1]} channels")
        if len(self.units) != data.shape[1]:
            raise InputError(self.source, "units", f"{len(self.units)} units for {data.shape[1]} channels")
        if data.shape[0] < 2:
            raise InputError(self.source, "data", f"needs at least 2 samples, got {data.shape[0]}")
        bad = first_non_finite(data)
        if bad is not None:
            i, c = bad
            raise InputError(self.source, f"channel {self.channel_names[c]!r}",
                             f"non-finite value {plain(data[i, c])} at sample {i}")

    @property
    def num_samples(self) -> int:
        """Number of samples (rows)."""
        return int(self.data.shape[0])

    @property
    def num_channels(self) -> int:
        """Number of channels (columns)."""
        return int(self.data.shape[1])

    @property
    def duration(self) -> float:
        """Length [s]: samples / sample rate."""
        return self.num_samples / self.sample_rate

    @property
    def size(self) -> RecordSize:
        """The record's size, for :func:`check_size`."""
        return RecordSize(self.source, self.num_samples, self.num_channels, float(self.sample_rate))
