"""CSV time-history parser: header, separator and decimal mark, data in blocks into one float64 array.

Accepted (see :mod:`.csvio` for the convention written):

* a header line of channel names, each optionally ``name [unit]``;
* optionally a second header line of units (a line none of whose fields is a number), which
  fills units the names did not give (a conflict is an error);
* a first column named ``time`` or ``t`` (unit ``s`` or ``ms``; case-insensitive): the sample
  rate is derived from it and the column must be uniform to 1 % of a sample period.  Without a
  time column the ``sample_rate`` argument is required; with both, they must agree;
* comma, semicolon or tab as the separator (the one that splits the header and the first data
  line into the same number of fields, the most frequent in the header first), ``#`` comment
  lines before the header, blank lines, a UTF-8 byte-order mark, quoted fields;
* with ``;`` or tab separators, a decimal comma (``0,5``), as European lab software exports it;
  one file uses one decimal mark (a file mixing ``0,5`` and ``0.5`` is refused).

The data are read a block of lines at a time (:class:`.csv_lines.LineSource`): numpy's parser
takes a block, and when it refuses one (or finds NaN/Inf), the block is parsed again cell by
cell to name the line, the column and the problem.  The lines are counted first, so the result
is allocated once, after the length guard; peak memory is the result plus a few MB.
"""
from __future__ import annotations

import bisect
import csv
import math
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .csv_lines import LineSource
from .records import InputError, plain, snap_sample_rate

TIME_NAMES = ("time", "t")
TIME_UNITS = {"": 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3}
_UNIT_RE = re.compile(r"^(.*?)\s*\[([^\[\]]*)\]$", re.DOTALL)
_SEPARATORS = (",", ";", "\t")
#: Largest allowed deviation of a time stamp from the uniform grid, in sample periods.
TIME_JITTER = 0.01


def split_name_unit(field: str) -> tuple[str, str]:
    """Split a header field ``"Fz_vert [N]"`` into ``("Fz_vert", "N")``; no brackets: unit ``""``.

    Parameters
    ----------
    field : str
        A header cell.

    Returns
    -------
    tuple of (str, str)
        Name and unit, stripped.
    """
    m = _UNIT_RE.match(field.strip())
    if m:
        return m.group(1).strip(), m.group(2).strip()
    return field.strip(), ""


def split_line(line: str, delimiter: str, lineno: int, source: str) -> list[str]:
    """The stripped fields of one line (csv quoting rules); InputError if it is not valid CSV.

    Parameters
    ----------
    line : str
        One line, with or without its terminator.
    delimiter : str
        Field separator.
    lineno : int
        Its number, for messages.
    source : str
        The file.

    Returns
    -------
    list of str
        The fields, each stripped of surrounding white space.
    """
    body = line.rstrip("\r\n")
    if "\r" in body or "\n" in body:
        raise InputError(source, f"line {lineno}", "line break character inside a line (lines must end in LF or CRLF)")
    try:
        row = next(csv.reader([body], delimiter=delimiter, skipinitialspace=True, strict=True), [])
    except csv.Error as exc:
        raise InputError(source, f"line {lineno}", f"unreadable CSV: {exc}") from None
    return [c.strip() for c in row]


def _is_number(text: str, decimal_comma: bool) -> bool:
    try:
        float(text.replace(",", ".") if decimal_comma else text)
    except ValueError:
        return False
    return True


def _choose_delimiter(header: str, first_data: str | None) -> str:
    """The separator: of those in the header (most frequent first), the one splitting the header
    and the first data line into the same number (> 1) of fields; else the most frequent."""
    counts = {d: header.count(d) for d in _SEPARATORS}
    candidates = sorted((d for d in _SEPARATORS if counts[d]), key=lambda d: -counts[d])
    if not candidates:
        return ","
    if first_data is not None:
        for d in candidates:
            try:
                a = next(csv.reader([header.strip("\r\n")], delimiter=d))
                b = next(csv.reader([first_data.strip("\r\n")], delimiter=d))
            except (csv.Error, StopIteration):
                continue
            if len(a) == len(b) > 1:
                return d
    return candidates[0]


@dataclass(frozen=True)
class CsvHeader:
    """What the header lines say.

    Attributes
    ----------
    names, units : tuple of str
        Every column, the time column included.
    delimiter : str
        Field separator.
    has_time : bool
        The first column is a time column.
    time_factor : float
        Seconds per unit of the time column.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    delimiter: str
    has_time: bool
    time_factor: float

    @property
    def ncol(self) -> int:
        """Number of columns."""
        return len(self.names)

    @property
    def first_data(self) -> int:
        """Index of the first data channel (1 with a time column)."""
        return 1 if self.has_time else 0


def _next_nonblank(lines: LineSource) -> tuple[int, str] | None:
    while (item := lines.line()) is not None:
        if item[1].strip():
            return item
    return None


def _names_units(cells: list[str], units_row: list[str] | None, source: str) -> tuple[list[str], list[str]]:
    names: list[str] = []
    units: list[str] = []
    for j, cell in enumerate(cells):
        name, unit = split_name_unit(cell)
        if not name:
            raise InputError(source, "header", f"column {j + 1} has no name")
        names.append(name)
        units.append(unit)
    if units_row is not None:
        if len(units_row) != len(names):
            raise InputError(source, "units", f"{len(units_row)} units for {len(names)} columns")
        for j, u in enumerate(units_row):
            u = u.strip().strip("[]").strip()
            if u and units[j] and u != units[j]:
                raise InputError(source, f"units of {names[j][:40]!r}",
                                 f"header says {units[j][:20]!r}, units line says {u[:20]!r}")
            units[j] = units[j] or u
    return names, units


def read_header(lines: LineSource, source: str) -> CsvHeader:
    """Read the header line(s) from ``lines``, leaving it at the first data line.

    Parameters
    ----------
    lines : LineSource
        At the start of the file.
    source : str
        The file, for messages.

    Returns
    -------
    CsvHeader
        Names, units, separator and time column.
    """
    while True:
        item = _next_nonblank(lines)
        if item is None:
            raise InputError(source, "header", "empty file (no header line)")
        if not item[1].strip().lstrip('"').startswith("#"):
            break
    header_no, header_line = item
    second = _next_nonblank(lines)
    delimiter = _choose_delimiter(header_line, None if second is None else second[1])
    cells = split_line(header_line, delimiter, header_no, source)
    units_row = None
    while second is not None:
        row = split_line(second[1], delimiter, second[0], source)
        if any(row):
            if not any(_is_number(c, delimiter != ",") for c in row):
                units_row = row
            else:
                lines.unread(second[1])
            break
        second = _next_nonblank(lines)
    names, units = _names_units(cells, units_row, source)
    has_time = names[0].lower() in TIME_NAMES
    if len(names) - has_time < 1:
        raise InputError(source, "header", "no data channels (only a time column)")
    factor = 1.0
    if has_time:
        if units[0].lower() not in TIME_UNITS:
            raise InputError(source, "time", f"unknown time unit {units[0][:20]!r} (s or ms)")
        factor = TIME_UNITS[units[0].lower()]
    return CsvHeader(tuple(names), tuple(units), delimiter, has_time, factor)


class BlockParser:
    """Parses blocks of data lines into float64 rows, keeping the file's decimal mark consistent.

    Parameters
    ----------
    header : CsvHeader
        The file's header.
    source : str
        The file, for messages.
    eol : str
        The file's line terminator, ``"\n"`` (LF or CRLF) or ``"\r"``.
    """

    def __init__(self, header: CsvHeader, source: str, eol: str = "\n") -> None:
        self.header = header
        self.source = source
        self.eol = eol
        self.decimal: str | None = None if header.delimiter != "," else "."
        self.decimal_line = 0

    def parse(self, first_line: int, text: str) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """Rows of a block of whole lines.

        Parameters
        ----------
        first_line : int
            Number of the block's first line.
        text : str
            Whole lines.

        Returns
        -------
        tuple of (numpy.ndarray, list of (int, int))
            Values (rows x ncol; blank lines skipped) and the map from rows to line numbers:
            each ``(row, line)`` pair starts a run of consecutive lines.
        """
        fast = self._fast(first_line, text)
        if fast is not None:
            return fast, [(0, first_line)]
        return self._slow(first_line, text)

    def _normalise(self, text: str) -> str:
        """The block with LF (or CR) line ends only."""
        return text.replace("\r\n", "\n") if self.eol == "\n" else text

    def _split(self, text: str) -> list[str]:
        lines = text.split(self.eol)
        if lines and lines[-1] == "":
            lines.pop()
        return lines

    def _fast(self, first_line: int, text: str) -> np.ndarray | None:
        """numpy's parser on the block, or None when the block needs the careful parser."""
        text = self._normalise(text)
        if '"' in text or ("\r" if self.eol == "\n" else "\n") in text:
            return None
        mark = None
        if self.header.delimiter != ",":
            comma, dot = "," in text, "." in text
            if comma and dot or (comma and self.decimal == ".") or (dot and self.decimal == ","):
                return None
            mark = "," if comma else "." if dot else None
            if comma:
                text = text.replace(",", ".")
        lines = self._split(text)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                values = np.loadtxt(lines, delimiter=self.header.delimiter, comments=None, ndmin=2,
                                    dtype=np.float64)
        except ValueError:
            return None
        if values.shape != (len(lines), self.header.ncol) or not np.isfinite(values).all():
            return None
        if mark is not None and self.decimal is None:
            self.decimal = mark
            self.decimal_line = first_line + text[:text.index(".")].count("\n")
        return values

    def _slow(self, first_line: int, text: str) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """Cell by cell, with the csv module: the exact line, column and problem of a bad value."""
        names, ncol = self.header.names, self.header.ncol
        rows: list[list[float]] = []
        runs: list[tuple[int, int]] = []
        for k, line in enumerate(self._split(self._normalise(text))):
            lineno = first_line + k
            cells = split_line(line, self.header.delimiter, lineno, self.source)
            if not any(cells):
                continue
            if len(cells) != ncol:
                raise InputError(self.source, f"line {lineno}",
                                 f"{len(cells)} values, expected {ncol} (ragged row)")
            if not runs or runs[-1][1] + (len(rows) - runs[-1][0]) != lineno:
                runs.append((len(rows), lineno))
            rows.append([self._number(cell, lineno, names[j]) for j, cell in enumerate(cells)])
        values = np.array(rows, dtype=np.float64).reshape(len(rows), ncol)
        return values, runs

    def _number(self, cell: str, lineno: int, name: str) -> float:
        label = f"line {lineno} column {name[:40]!r}"
        text = cell
        if self.header.delimiter != ",":
            mark = "," if "," in cell else "." if "." in cell else None
            if mark is not None and self.decimal not in (None, mark):
                raise InputError(self.source, label, f"decimal {'comma' if mark == ',' else 'point'} in "
                                 f"{cell[:40]!r}, but line {self.decimal_line} uses a decimal "
                                 f"{'point' if mark == ',' else 'comma'}: use one decimal mark")
            if mark is not None and self.decimal is None:
                self.decimal, self.decimal_line = mark, lineno
            text = cell.replace(",", ".")
        try:
            v = float(text)
        except ValueError:
            raise InputError(self.source, label, "empty value" if not cell else f"not a number: {cell[:40]!r}") from None
        if not math.isfinite(v):
            raise InputError(self.source, label, f"non-finite value {cell[:40]!r}")
        return v


class LineMap:
    """Row -> line number, stored as runs of consecutive lines (tiny for a clean file)."""

    def __init__(self) -> None:
        self._rows: list[int] = []
        self._lines: list[int] = []

    def add(self, row0: int, runs: list[tuple[int, int]]) -> None:
        """Record the runs of a block.

        Parameters
        ----------
        row0 : int
            The block's first row in the whole record.
        runs : list of (int, int)
            ``(row in the block, line number)`` starting each run, from :meth:`BlockParser.parse`.
        """
        for r, line in runs:
            self._rows.append(row0 + r)
            self._lines.append(line)

    def __call__(self, row: int) -> int:
        i = bisect.bisect_right(self._rows, row) - 1
        return self._lines[i] + row - self._rows[i]


def rate_from_time(t: np.ndarray, line_of: Callable[[int], int], source: str) -> float:
    """Sample rate from a time column [s]; InputError unless strictly increasing and uniform.

    Parameters
    ----------
    t : numpy.ndarray
        Time stamps [s].
    line_of : callable
        Row -> line number, for messages.
    source : str
        The file.

    Returns
    -------
    float
        The rate [Hz], snapped to 1 mHz when the rounding of the stamps explains the difference.
    """
    step = np.diff(t)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(source, "time", f"not increasing at line {line_of(k)} ({plain(t[k - 1])} then {plain(t[k])})")
    del step
    k = np.arange(t.size, dtype=np.float64)
    km = k - k.mean()
    del k
    dt = float(np.dot(km, t - t.mean()) / np.dot(km, km))      # least-squares sample period
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(source, "time", "time column spans no time")
    resid = t - (t.mean() + dt * km)
    dev = np.abs(resid) / dt
    j = int(np.argmax(dev))
    if dev[j] > TIME_JITTER:
        raise InputError(source, "time", f"not uniformly sampled: line {line_of(j)} is {dev[j]:.3g} "
                         f"sample periods off a {1 / dt:g} Hz grid")
    rate = 1.0 / dt
    if not math.isfinite(rate):
        raise InputError(source, "time", "sample rate is not finite")
    # Time stamps printed with few digits leave the fitted rate slightly off the nominal one:
    # snap to 1 mHz when that is within what the rounding of the stamps can explain.
    snapped = round(rate, 3)
    tolerance = max(1e-6, 4.0 * float(np.abs(resid).max()) / (t[-1] - t[0]))
    if snapped > 0 and abs(snapped - rate) <= tolerance * rate:
        return float(snapped)
    return snap_sample_rate(rate)
