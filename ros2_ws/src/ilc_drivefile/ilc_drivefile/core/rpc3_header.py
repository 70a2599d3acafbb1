"""RPC III header: parsing and checking the header records, the data layout, building headers.

Layout (as written by MTS RPC tools and the common open readers):

* **Header**: ``NUM_HEADER_BLOCKS`` blocks of 512 bytes, each holding 4 records of 128 bytes:
  a 32-byte key and a 96-byte value, ASCII (we accept Latin-1), NUL-terminated and padded with
  NULs (spaces are accepted too).  The first three records are ``FORMAT``,
  ``NUM_HEADER_BLOCKS`` and ``NUM_PARAMS``; ``NUM_PARAMS`` counts all records in use, including
  those three.  Records after ``NUM_PARAMS`` are padding and ignored.
* **Data** starts at ``NUM_HEADER_BLOCKS * 512``.  The record holds ``FRAMES * PTS_PER_FRAME``
  points per channel, stored *demultiplexed by groups*: each group holds ``PTS_PER_GROUP``
  points of channel 1, then ``PTS_PER_GROUP`` points of channel 2, and so on.
  ``PTS_PER_GROUP`` is a multiple of ``PTS_PER_FRAME``; the last group is padded to full size.
  (A file whose last group is stored short, only the frames in use, is read too.)
* ``DATA_TYPE`` ``SHORT_INTEGER`` (the RPC default when the key is missing): int16 counts,
  engineering value = count * ``SCALE.CHAN_n``; ``INT_FULL_SCALE`` (normally 32752) is the
  largest count used and informative only.  ``FLOATING_POINT``: float32 values in engineering
  units (``SCALE.CHAN_n`` is written as 1 and not applied on reading).
* ``FORMAT`` ``BINARY`` and ``BINARY_IEEE_LITTLE_END`` mean little-endian numbers,
  ``BINARY_IEEE_BIG_END`` big-endian; ``ASCII`` is not supported.
* The record length: the optional key ``SAMPLES`` (written by some tools, and by us) gives the
  number of valid points when the last frame is padded; without it the length is
  ``FRAMES * PTS_PER_FRAME``.  ``HALF_FRAMES`` is checked but the data are returned as stored.

Keys are matched case-insensitively; unknown keys are kept in the header dictionary.  Every
problem raises :class:`InputError` naming the file and the offending key.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .records import InputError, RecordSize, leading_bytes, plain, snap_sample_rate

BLOCK_BYTES = 512
RECORD_BYTES = 128
KEY_BYTES = 32
VALUE_BYTES = 96
RECORDS_PER_BLOCK = BLOCK_BYTES // RECORD_BYTES

#: Largest count written for SHORT_INTEGER data (the RPC III default, 2**15 - 16).
INT_FULL_SCALE = 32752
#: Limits that keep a corrupt header from making us allocate or loop without bound.
MAX_HEADER_BLOCKS = 1024
MAX_CHANNELS = 1024
MAX_COUNT = 2**40

LITTLE_FORMATS = ("BINARY", "BINARY_IEEE_LITTLE_END")
BIG_FORMATS = ("BINARY_IEEE_BIG_END",)
DATA_TYPES = {"SHORT_INTEGER": "i2", "FLOATING_POINT": "f4"}
_KEY_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_. ")


def _text(raw: bytes) -> str:
    """Decode a NUL-terminated, NUL- or space-padded header field."""
    return raw.split(b"\0", 1)[0].decode("latin-1").strip()


def printable(key: str) -> str:
    """``key`` with every character but printable ASCII escaped, so that it can stand in a one-line message.

    Header text comes from a binary file: only ASCII reaches a message (values are shown with
    :func:`ascii`, which escapes the same way).

    Parameters
    ----------
    key : str
        A header key as decoded (Latin-1).

    Returns
    -------
    str
        At most 32 characters, escaped.
    """
    return "".join(c if " " <= c <= "~" else ascii(c)[1:-1] for c in key[:KEY_BYTES])


def _unquote(value: str) -> str:
    """Remove one pair of enclosing double quotes (RPC allows quoted multi-word descriptions)."""
    if len(value) >= 2 and value[0] == value[-1] == '"':
        return value[1:-1]
    return value


def header_int(source: str, key: str, header: Mapping[str, str], default: int | None = None) -> int:
    """Integer value of ``key``; InputError if missing (and no default) or not an integer.

    Parameters
    ----------
    source : str
        The file, for messages.
    key : str
        The header key.
    header : mapping
        The header records.
    default : int, optional
        Value when the key is missing.

    Returns
    -------
    int
        The value (``1.0e3`` is accepted as 1000), at most :data:`MAX_COUNT` in magnitude.
    """
    if key not in header:
        if default is not None:
            return default
        raise InputError(source, key, "missing required key")
    text = header[key]
    try:
        value: int | float = float(text) if any(c in text for c in ".eE") else int(text)
    except ValueError:
        raise InputError(source, key, f"not an integer: {ascii(text[:40])}") from None
    if isinstance(value, float):
        if not (math.isfinite(value) and value == int(value)):
            raise InputError(source, key, f"not an integer: {ascii(text[:40])}")
        value = int(value)
    if abs(value) > MAX_COUNT:
        raise InputError(source, key, f"{ascii(text[:40])} is too large (at most {MAX_COUNT})")
    return value


def header_float(source: str, key: str, header: Mapping[str, str]) -> float:
    """Finite float value of ``key``; InputError if missing or not a finite number.

    Parameters
    ----------
    source : str
        The file, for messages.
    key : str
        The header key.
    header : mapping
        The header records.

    Returns
    -------
    float
        The value.
    """
    if key not in header:
        raise InputError(source, key, "missing required key")
    text = header[key]
    try:
        value = float(text)
    except ValueError:
        raise InputError(source, key, f"not a number: {ascii(text[:40])}") from None
    if not math.isfinite(value):
        raise InputError(source, key, f"not a finite number: {ascii(text[:40])}")
    return value


def _first_records(buf: bytes, source: str) -> dict[str, str]:
    """The three position-sensitive records; InputError if ``buf`` is not an RPC III header."""
    first_key = buf[:KEY_BYTES].split(b"\0", 1)[0].rstrip(b" ")
    if not first_key or any(chr(b) not in _KEY_CHARS for b in first_key):
        raise InputError(source, "FORMAT", f"not an RPC III file (starts with bytes {leading_bytes(buf)})")
    if len(buf) < 3 * RECORD_BYTES:
        raise InputError(source, "header", f"truncated: {len(buf)} bytes, a header needs at least 512")
    first: dict[str, str] = {}
    for i in range(3):
        rec = buf[i * RECORD_BYTES:(i + 1) * RECORD_BYTES]
        first[_text(rec[:KEY_BYTES]).upper()] = _text(rec[KEY_BYTES:])
    for key in ("FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS"):
        if key not in first:
            found = ", ".join(repr(printable(k)) for k in first)
            raise InputError(source, key, f"missing from the first three header records (found {found})")
    return first


def header_blocks(buf: bytes, source: str = "<bytes>") -> int:
    """``NUM_HEADER_BLOCKS`` from the first block of a file, checked: how many bytes the header has / 512.

    Parameters
    ----------
    buf : bytes
        At least the file's first 384 bytes (the first three records).
    source : str
        The file, for messages.

    Returns
    -------
    int
        Header blocks, 1..MAX_HEADER_BLOCKS.
    """
    if len(buf) == 0:
        raise InputError(source, "header", "empty file")
    blocks = header_int(source, "NUM_HEADER_BLOCKS", _first_records(buf, source))
    if not 1 <= blocks <= MAX_HEADER_BLOCKS:
        raise InputError(source, "NUM_HEADER_BLOCKS", f"{blocks} is outside 1..{MAX_HEADER_BLOCKS}")
    return blocks


def parse_header(buf: bytes, source: str = "<bytes>") -> dict[str, str]:
    """Parse the header records of an RPC III file whose start is ``buf``.

    Parameters
    ----------
    buf : bytes
        The file's first bytes: at least the whole header (the data may follow).
    source : str
        The file, for messages.

    Returns
    -------
    dict of str to str
        Keys (upper case) and values (stripped strings) in file order.  ``FORMAT``,
        ``NUM_HEADER_BLOCKS`` and ``NUM_PARAMS`` must be the first three records (in any
        order, since some tools swap them).
    """
    blocks = header_blocks(buf, source)
    params = header_int(source, "NUM_PARAMS", _first_records(buf, source))
    if not 3 <= params <= blocks * RECORDS_PER_BLOCK:
        raise InputError(source, "NUM_PARAMS",
                         f"{params} records do not fit in {blocks} header block(s) (3..{blocks * 4})")
    if len(buf) < blocks * BLOCK_BYTES:
        raise InputError(source, "NUM_HEADER_BLOCKS", f"file truncated in the header: {len(buf)} bytes, "
                         f"header declares {blocks * BLOCK_BYTES}")
    header: dict[str, str] = {}
    for i in range(params):
        rec = buf[i * RECORD_BYTES:(i + 1) * RECORD_BYTES]
        key = _text(rec[:KEY_BYTES]).upper()
        if not key:
            continue  # empty record: tolerated (some writers leave gaps)
        value = _text(rec[KEY_BYTES:])
        if key in header and header[key] != value:
            raise InputError(source, printable(key),
                             f"given twice with different values ({ascii(header[key][:20])}, {ascii(value[:20])})")
        header[key] = value
    return header


@dataclass(frozen=True)
class Rpc3Layout:
    """Everything needed to read an RPC III file's data, checked against the file's size.

    Attributes
    ----------
    source : str
        The file.
    dtype : numpy.dtype
        Stored number type with byte order (``<i2``, ``>f4``, ...).
    data_type : str
        ``SHORT_INTEGER`` or ``FLOATING_POINT``.
    channels, pts_per_frame, pts_per_group, frames, samples : int
        Header values; ``samples`` is the record length returned.
    sample_rate : float
        1/DELTA_T, snapped to the nominal rate.
    channel_names, units : tuple of str
        From ``DESC.CHAN_n`` and ``UNITS.CHAN_n``.
    scales : numpy.ndarray
        Engineering units per count (SHORT_INTEGER), ones for FLOATING_POINT.
    data_start : int
        Byte offset of the data.
    group_sizes : tuple of int
        Points per channel stored in each group (the last may be short).
    header : dict
        All header records.
    """

    source: str
    dtype: np.dtype
    data_type: str
    channels: int
    pts_per_frame: int
    pts_per_group: int
    frames: int
    samples: int
    sample_rate: float
    channel_names: tuple[str, ...]
    units: tuple[str, ...]
    scales: np.ndarray
    data_start: int
    group_sizes: tuple[int, ...]
    header: dict[str, str]

    @property
    def size(self) -> RecordSize:
        """The record's size, known before the data are read (for the length guard)."""
        return RecordSize(self.source, self.samples, self.channels, self.sample_rate)


def _number_type(header: Mapping[str, str], source: str) -> tuple[str, np.dtype]:
    """DATA_TYPE and the stored numpy dtype, from FORMAT, FILE_TYPE and DATA_TYPE."""
    fmt = header["FORMAT"].upper()
    if fmt in LITTLE_FORMATS:
        order = "<"
    elif fmt in BIG_FORMATS:
        order = ">"
    else:
        raise InputError(source, "FORMAT", f"unsupported format {ascii(header['FORMAT'][:40])} "
                         "(expected BINARY, BINARY_IEEE_LITTLE_END or BINARY_IEEE_BIG_END)")
    file_type = header.get("FILE_TYPE", "TIME_HISTORY").upper()
    if file_type != "TIME_HISTORY":
        raise InputError(source, "FILE_TYPE", f"{ascii(header['FILE_TYPE'][:40])} is not TIME_HISTORY")
    data_type = header.get("DATA_TYPE", "SHORT_INTEGER").upper()
    if data_type not in DATA_TYPES:
        raise InputError(source, "DATA_TYPE", f"unknown data type {ascii(header['DATA_TYPE'][:40])} "
                         "(expected SHORT_INTEGER or FLOATING_POINT)")
    return data_type, np.dtype(order + DATA_TYPES[data_type])


def _shape(header: Mapping[str, str], source: str) -> tuple[int, float, int, int, int, int]:
    """channels, delta_t, pts_per_frame, pts_per_group, frames, samples; each range-checked."""
    channels = header_int(source, "CHANNELS", header)
    if not 1 <= channels <= MAX_CHANNELS:
        raise InputError(source, "CHANNELS", f"{channels} is outside 1..{MAX_CHANNELS}")
    delta_t = header_float(source, "DELTA_T", header)
    if delta_t <= 0:
        raise InputError(source, "DELTA_T", f"must be positive, got {ascii(header['DELTA_T'][:40])}")
    ppf = header_int(source, "PTS_PER_FRAME", header)
    if ppf < 1:
        raise InputError(source, "PTS_PER_FRAME", f"must be positive, got {ppf}")
    ppg = header_int(source, "PTS_PER_GROUP", header)
    if ppg < ppf or ppg % ppf:
        raise InputError(source, "PTS_PER_GROUP", f"{ppg} is not a positive multiple of PTS_PER_FRAME={ppf}")
    frames = header_int(source, "FRAMES", header)
    if frames < 1:
        raise InputError(source, "FRAMES", f"must be positive, got {frames}")
    points = frames * ppf
    if points < 2:
        raise InputError(source, "FRAMES", f"record of {points} point(s), at least 2 needed")
    samples = header_int(source, "SAMPLES", header, default=points)
    if not 2 <= samples <= points:
        raise InputError(source, "SAMPLES", f"{samples} is outside 2..FRAMES*PTS_PER_FRAME={points}")
    half_frames = header_int(source, "HALF_FRAMES", header, default=0)
    if half_frames not in (0, 1):
        raise InputError(source, "HALF_FRAMES", f"must be 0 or 1, got {half_frames}")
    return channels, delta_t, ppf, ppg, frames, samples


def _channels(header: Mapping[str, str], source: str, channels: int,
              data_type: str) -> tuple[tuple[str, ...], tuple[str, ...], np.ndarray]:
    """Names, units and scales of the channels."""
    names: list[str] = []
    units: list[str] = []
    scales = np.ones(channels)
    for n in range(1, channels + 1):
        names.append(_unquote(header.get(f"DESC.CHAN_{n}", f"CHAN_{n}")) or f"CHAN_{n}")
        units.append(_unquote(header.get(f"UNITS.CHAN_{n}", "")))
        if data_type == "SHORT_INTEGER":
            key = f"SCALE.CHAN_{n}"
            scale = header_float(source, key, header)
            if scale == 0:
                raise InputError(source, key, "scale is zero")
            scales[n - 1] = scale
    return tuple(names), tuple(units), scales


def data_layout(header: Mapping[str, str], source: str, file_size: int) -> Rpc3Layout:
    """Check ``header`` and work out where the data are, from the header and the file size.

    Parameters
    ----------
    header : mapping
        From :func:`parse_header`.
    source : str
        The file, for messages.
    file_size : int
        Size of the whole file [bytes]: the header's numbers are not trusted beyond it.

    Returns
    -------
    Rpc3Layout
        Shape, types, scales and group sizes; nothing has been allocated for the data.
    """
    data_type, dtype = _number_type(header, source)
    channels, delta_t, ppf, ppg, frames, samples = _shape(header, source)
    names, units, scales = _channels(header, source, channels, data_type)
    start = header_int(source, "NUM_HEADER_BLOCKS", header) * BLOCK_BYTES
    available = file_size - start
    points = frames * ppf
    groups, rest = divmod(points, ppg)
    full_bytes = (groups + (rest > 0)) * ppg * channels * dtype.itemsize
    short_bytes = (groups * ppg + rest) * channels * dtype.itemsize
    if available >= full_bytes:
        sizes = (ppg,) * (groups + (rest > 0))
    elif 0 <= available - short_bytes < BLOCK_BYTES:
        # last group stored short (only the frames in use), possibly padded to a 512-byte block;
        # any other size between the two layouts is a truncated file, not this variant
        sizes = (ppg,) * groups + ((rest,) if rest else ())
    else:
        raise InputError(source, "FRAMES",
                         f"file truncated: {channels} channel(s) x {frames} frame(s) x {ppf} points need "
                         f"{full_bytes} data bytes, file has {max(available, 0)}")
    rate = snap_sample_rate(1.0 / delta_t)
    if not math.isfinite(rate):
        raise InputError(source, "DELTA_T", f"sample period {plain(delta_t)} gives no finite sample rate")
    return Rpc3Layout(source=source, dtype=dtype, data_type=data_type, channels=channels, pts_per_frame=ppf,
                      pts_per_group=ppg, frames=frames, samples=samples, sample_rate=rate,
                      channel_names=names, units=units, scales=scales, data_start=start,
                      group_sizes=sizes, header=dict(header))


def _record(source: str, key: str, value: object) -> bytes:
    """One 128-byte header record, NUL padded; InputError if key or value do not fit."""
    text = value if isinstance(value, str) else (repr(float(value)) if isinstance(value, float) else str(value))
    if "\0" in text or "\n" in text:
        raise InputError(source, key, "value contains a NUL or newline character")
    try:
        k = key.encode("ascii")
        v = text.encode("latin-1")
    except UnicodeEncodeError:
        raise InputError(source, key, f"value {text[:40]!r} is not Latin-1 text") from None
    if len(k) >= KEY_BYTES:
        raise InputError(source, key, f"key longer than {KEY_BYTES - 1} characters")
    if len(v) >= VALUE_BYTES:
        raise InputError(source, key, f"value longer than {VALUE_BYTES - 1} characters: {text[:40]!r}...")
    return k.ljust(KEY_BYTES, b"\0") + v.ljust(VALUE_BYTES, b"\0")


def build_header(params: Sequence[tuple[str, object]], source: str) -> bytes:
    """The header blocks for ``params`` (every record but the first three), little endian.

    Parameters
    ----------
    params : sequence of (key, value)
        Records in file order; floats are written with their round-trip repr.
    source : str
        The destination, for messages.

    Returns
    -------
    bytes
        ``FORMAT``, ``NUM_HEADER_BLOCKS``, ``NUM_PARAMS`` and the records, padded with NULs to
        whole 512-byte blocks.
    """
    num_params = len(params) + 3
    blocks = -(-num_params // RECORDS_PER_BLOCK)
    if blocks > MAX_HEADER_BLOCKS:
        raise InputError(source, "NUM_HEADER_BLOCKS", f"{blocks} header blocks needed, at most {MAX_HEADER_BLOCKS}")
    records = [_record(source, "FORMAT", "BINARY_IEEE_LITTLE_END"),
               _record(source, "NUM_HEADER_BLOCKS", blocks),
               _record(source, "NUM_PARAMS", num_params)]
    records += [_record(source, key, value) for key, value in params]
    return b"".join(records).ljust(blocks * BLOCK_BYTES, b"\0")
