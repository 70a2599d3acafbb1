"""CSV time histories: streaming reader and writer, one column per channel, an optional time column first.

Convention written (and documented in ``docs/default_target.md``)::

    time [s],Fx_long [N],Fy_lat [N],Fz_vert [N]
    0.0,0.0,0.0,0.0
    0.00390625,...

What the reader accepts is in :mod:`.csv_parse`.  Every problem raises :class:`InputError` with
one line naming the file, the line/column and the problem.  Neither direction holds the file's
text: the reader counts the lines, allocates the float64 result once (after the length guard)
and fills it a block of lines at a time; the writer formats a block of rows at a time.
"""
from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np

from .atomic import atomic_open
from .csv_lines import LineSource, count_lines, peek
from .csv_parse import TIME_NAMES, BlockParser, CsvHeader, LineMap, rate_from_time, read_header, split_name_unit
from .records import InputError, RecordSize, TimeHistory, check_size, open_input, plain

__all__ = ["TIME_NAMES", "csv_chunks", "csv_size", "decode_csv", "encode_csv", "read_csv", "split_name_unit",
           "write_csv"]

#: Rows formatted at a time when writing.
WRITE_ROWS = 2048

_Block = tuple[np.ndarray, list[tuple[int, int]]]


@dataclass
class _Scan:
    """A CSV file opened for reading: header parsed, lines counted, first block parsed."""

    source: str
    header: CsvHeader
    lines: LineSource
    parser: BlockParser
    max_rows: int
    first: _Block | None
    sample_rate: float | None

    @property
    def size(self) -> RecordSize:
        """Upper bound of the record's size (every remaining line a sample), for the length guard."""
        return RecordSize(self.source, self.max_rows, self.header.ncol - self.header.first_data, self.sample_rate)


def _stated_rate(source: str, header: CsvHeader, sample_rate: float | None) -> float | None:
    if header.has_time:
        return None
    if sample_rate is None:
        raise InputError(source, "sample_rate", "no time column (first column named 'time') and no sample rate given")
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise InputError(source, "sample_rate", f"must be a positive number, got {plain(sample_rate)}")
    return float(sample_rate)


def _scan(fh: BinaryIO, source: str, sample_rate: float | None) -> _Scan:
    eol = peek(fh, source)
    total = count_lines(fh, eol)
    lines = LineSource(fh, source, eol)
    header = read_header(lines, source)
    rate = _stated_rate(source, header, sample_rate)
    parser = BlockParser(header, source, eol.decode())
    max_rows = max(total - lines.lineno, 0)
    item = lines.block()
    first = None if item is None else parser.parse(*item)
    if rate is None and first is not None and first[0].shape[0] >= 2:
        span = (first[0][-1, 0] - first[0][0, 0]) * header.time_factor
        rate = (first[0].shape[0] - 1) / span if span > 0 else None
    return _Scan(source, header, lines, parser, max_rows, first, rate)


def _fill(scan: _Scan, sample_rate: float | None, max_bytes: int | None) -> TimeHistory:
    """Allocate the result once (after the length guard) and fill it block by block."""
    check_size(scan.size, max_bytes)
    hdr = scan.header
    data = np.empty((scan.max_rows, hdr.ncol - hdr.first_data), dtype=np.float64)
    t = np.empty(scan.max_rows if hdr.has_time else 0, dtype=np.float64)
    line_of = LineMap()
    n = 0
    block, scan.first = scan.first, None
    while block is not None:
        values, runs = block
        rows = values.shape[0]
        data[n:n + rows] = values[:, hdr.first_data:]
        if hdr.has_time:
            t[n:n + rows] = values[:, 0]
        line_of.add(n, runs)
        n += rows
        del values, block
        item = scan.lines.block()
        block = None if item is None else scan.parser.parse(*item)
    if n < 2:
        raise InputError(scan.source, "data", f"needs at least 2 data rows, got {n}")
    if n < data.shape[0]:
        data.resize((n, data.shape[1]), refcheck=False)   # in place: no second copy
    if hdr.has_time:
        rate = rate_from_time(t[:n] * hdr.time_factor, line_of, scan.source)
        if sample_rate is not None and not math.isclose(rate, sample_rate, rel_tol=1e-6):
            raise InputError(scan.source, "sample_rate", f"time column gives {plain(rate)} Hz, the stated "
                             f"sample rate is {plain(sample_rate)} Hz")
    else:
        rate = float(scan.sample_rate or 0.0)
    return TimeHistory(data=data, sample_rate=rate, channel_names=hdr.names[hdr.first_data:],
                       units=hdr.units[hdr.first_data:], source=scan.source)


def read_csv(path: str | os.PathLike[str], sample_rate: float | None = None,
             max_bytes: int | None = None) -> TimeHistory:
    """Read a CSV time history (UTF-8), streaming.

    Parameters
    ----------
    path : str or path-like
        The file.
    sample_rate : float, optional
        Needed when there is no time column; checked against the time column if there is one.
    max_bytes : int, optional
        Length guard: refuse a record whose float64 size would exceed it, before allocating it
        (the size counts every line after the header as a sample).

    Returns
    -------
    TimeHistory
        The data channels (the time column becomes the sample rate).
    """
    with open_input(path) as (source, fh, _):
        try:
            return _fill(_scan(fh, source, sample_rate), sample_rate, max_bytes)
        except OSError as exc:
            raise InputError(source, "file", exc.strerror or str(exc)) from None


def csv_size(path: str | os.PathLike[str], sample_rate: float | None = None) -> RecordSize:
    """Size of a CSV record without reading it all: the header, the first block, a count of lines.

    Parameters
    ----------
    path : str or path-like
        The file.
    sample_rate : float, optional
        As for :func:`read_csv`.

    Returns
    -------
    RecordSize
        Samples (an upper bound: every line after the header), channels, and the sample rate
        (stated, or estimated from the first rows' time stamps).
    """
    with open_input(path) as (source, fh, _):
        return _scan(fh, source, sample_rate).size


def decode_csv(text: str, source: str = "<text>", sample_rate: float | None = None,
               max_bytes: int | None = None) -> TimeHistory:
    """Parse CSV ``text`` into a :class:`TimeHistory` (see :mod:`.csv_parse` for the format).

    Parameters
    ----------
    text : str
        The whole file.
    source : str
        Names it in messages and becomes ``TimeHistory.source``.
    sample_rate, max_bytes
        As for :func:`read_csv`.

    Returns
    -------
    TimeHistory
        The record.
    """
    fh = io.BytesIO(text.encode("utf-8", "surrogatepass"))
    return _fill(_scan(fh, source, sample_rate), sample_rate, max_bytes)


def csv_chunks(th: TimeHistory, *, time_column: bool = True, source: str | None = None,
               rows: int = WRITE_ROWS) -> Iterator[str]:
    """CSV text of ``th``, a block of ``rows`` rows at a time: header ``time [s],name [unit],...`` first.

    Parameters
    ----------
    th : TimeHistory
        The record.
    time_column : bool
        Write ``time [s]`` (sample index / rate) as the first column.
    source : str, optional
        Names the destination in errors (default ``th.source``).
    rows : int
        Rows per chunk.

    Yields
    ------
    str
        The header line, then blocks of rows; values in Python's shortest round-trip repr, so
        reading the text back gives the same float64 numbers.
    """
    src = th.source if source is None else source
    if not time_column and th.channel_names[0].strip().lower() in TIME_NAMES:
        raise InputError(src, "header", f"first channel is named {th.channel_names[0]!r}: it would be read "
                         "back as a time column; write with time_column=True")
    out = io.StringIO(newline="")
    head = [f"{n} [{u}]" for n, u in zip(th.channel_names, th.units)]
    csv.writer(out, lineterminator="\n").writerow((["time [s]"] if time_column else []) + head)
    yield out.getvalue()
    for r0 in range(0, th.num_samples, rows):
        block = th.data[r0:r0 + rows].tolist()
        if time_column:
            t = (np.arange(r0, r0 + len(block)) / th.sample_rate).tolist()
            yield "".join(",".join(map(repr, [ti, *row])) + "\n" for ti, row in zip(t, block))
        else:
            yield "".join(",".join(map(repr, row)) + "\n" for row in block)


def encode_csv(th: TimeHistory, *, time_column: bool = True, source: str | None = None) -> str:
    """CSV text for ``th`` in one string (small records; :func:`write_csv` streams).

    Parameters
    ----------
    th : TimeHistory
        The record.
    time_column : bool
        Write a ``time [s]`` column first.
    source : str, optional
        Names the destination in errors.

    Returns
    -------
    str
        The whole file.
    """
    return "".join(csv_chunks(th, time_column=time_column, source=source))


def write_csv(path: str | os.PathLike[str], th: TimeHistory, *, time_column: bool = True) -> None:
    """Write ``th`` as CSV (UTF-8), streaming, atomically (:func:`.atomic.atomic_open`).

    Parameters
    ----------
    path : str or path-like
        Destination.
    th : TimeHistory
        The record.
    time_column : bool
        Write a ``time [s]`` column first.
    """
    target = os.fspath(path)
    chunks = csv_chunks(th, time_column=time_column, source=target)
    header = next(chunks)  # raises before the destination is touched
    with atomic_open(target) as fh:
        fh.write(header.encode("utf-8"))
        for chunk in chunks:
            fh.write(chunk.encode("utf-8"))
