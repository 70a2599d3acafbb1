"""RPC III time-history files (MTS ``.rsp`` / ``.tim`` / ``.drv`` / ``.rpc``): streaming reader, and the public API.

The header and the data layout are in :mod:`.rpc3_header` (see its docstring for the format),
the writer in :mod:`.rpc3_write`; this module reads and re-exports the writer's names, so
``rpc3.decode_rpc3 / encode_rpc3 / read_rpc3 / write_rpc3 / write_drive`` are all here.

Reading never holds more than the float64 result and one chunk of a few MB of raw data: the
file is read group by group (:func:`read_rpc3`), and the header's size is known, and checked
against the length guard, before the result is allocated.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from typing import BinaryIO

import numpy as np

from .records import InputError, TimeHistory, check_size, open_input, plain
from .rpc3_header import BLOCK_BYTES, INT_FULL_SCALE, Rpc3Layout, data_layout, header_blocks, parse_header
from .rpc3_write import (CHUNK_BYTES, ChannelClip, ClipReport, FullScale, encode_rpc3, short_integer_scales,
                         write_drive, write_rpc3)

__all__ = ["INT_FULL_SCALE", "ChannelClip", "ClipReport", "FullScale", "Rpc3Layout", "decode_rpc3",
           "encode_rpc3", "parse_header", "read_rpc3", "read_rpc3_layout", "short_integer_scales",
           "write_drive", "write_rpc3"]


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------
def _groups_per_chunk(layout: Rpc3Layout) -> int:
    group_bytes = layout.pts_per_group * layout.channels * layout.dtype.itemsize
    return max(1, CHUNK_BYTES // group_bytes)


def _demux(layout: Rpc3Layout, fetch: Callable[[int], np.ndarray]) -> np.ndarray:
    """samples x channels float64 from the stored groups; ``fetch(count)`` returns the next values.

    Reads ``_groups_per_chunk`` groups at a time, so that the only large allocation is the
    result.  SHORT_INTEGER counts are scaled; FLOATING_POINT values are checked to be finite.
    """
    ch, ppg, n = layout.channels, layout.pts_per_group, layout.samples
    out = np.empty((n, ch), dtype=np.float64)
    sizes = layout.group_sizes
    step = _groups_per_chunk(layout)
    row = 0
    g = 0
    while g < len(sizes) and row < n:
        take = [s for s in sizes[g:g + step] if s == ppg] or [sizes[g]]   # full groups, or the short one
        size = take[0]
        raw = fetch(len(take) * size * ch)
        block = raw.reshape(len(take), ch, size).transpose(0, 2, 1).reshape(len(take) * size, ch)
        use = min(block.shape[0], n - row)
        if layout.data_type == "FLOATING_POINT":
            _check_finite(layout, block[:use], row)
        dest = out[row:row + use]
        dest[...] = block[:use]
        if layout.data_type == "SHORT_INTEGER":
            dest *= layout.scales
        row += use
        g += len(take)
    return out


def _check_finite(layout: Rpc3Layout, block: np.ndarray, row0: int) -> None:
    ok = np.isfinite(block)
    if not ok.all():
        i, c = np.argwhere(~ok)[0]
        raise InputError(layout.source, f"DESC.CHAN_{c + 1}", f"channel {ascii(layout.channel_names[c])} has a "
                         f"non-finite value {plain(block[i, c])} at sample {row0 + int(i)}")


def _history(layout: Rpc3Layout, data: np.ndarray) -> TimeHistory:
    return TimeHistory(data=data, sample_rate=layout.sample_rate, channel_names=layout.channel_names,
                       units=layout.units, source=layout.source)


def decode_rpc3(buf: bytes, source: str = "<bytes>", max_bytes: int | None = None) -> TimeHistory:
    """Decode the bytes of an RPC III time-history file into a :class:`TimeHistory`.

    Parameters
    ----------
    buf : bytes
        The whole file.
    source : str
        Names the file in error messages and becomes ``TimeHistory.source``.
    max_bytes : int, optional
        Length guard: refuse (``InputError``, field ``length``) a record whose float64 size
        exceeds it, before allocating it.

    Returns
    -------
    TimeHistory
        The record; never allocates more than the size of ``buf`` allows, whatever the header says.
    """
    layout = data_layout(parse_header(buf, source), source, len(buf))
    check_size(layout.size, max_bytes)
    view = memoryview(buf)
    pos = layout.data_start

    def fetch(count: int) -> np.ndarray:
        nonlocal pos
        arr = np.frombuffer(view, dtype=layout.dtype, count=count, offset=pos)
        pos += count * layout.dtype.itemsize
        return arr

    return _history(layout, _demux(layout, fetch))


def _read_layout(source: str, fh: BinaryIO, size: int) -> Rpc3Layout:
    """Read the header (the first block, then as many as it declares) and check the layout."""
    try:
        head = fh.read(BLOCK_BYTES)
        head += fh.read(max(0, header_blocks(head, source) * BLOCK_BYTES - len(head)))
    except OSError as exc:
        raise InputError(source, "file", exc.strerror or str(exc)) from None
    return data_layout(parse_header(head, source), source, size)


def read_rpc3_layout(path: str | os.PathLike[str]) -> Rpc3Layout:
    """The header and data layout of an RPC III file, without reading its data.

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    Rpc3Layout
        Checked against the file's size; ``.size`` gives the record's size for the length guard.
    """
    with open_input(path) as (source, fh, size):
        return _read_layout(source, fh, size)


def read_rpc3(path: str | os.PathLike[str], max_bytes: int | None = None) -> TimeHistory:
    """Read an RPC III time-history file, streaming; InputError (one line: file, key, problem) if malformed.

    Parameters
    ----------
    path : str or path-like
        The file.
    max_bytes : int, optional
        Length guard: refuse a record whose float64 size exceeds it, from the header alone.

    Returns
    -------
    TimeHistory
        samples x channels float64; peak memory is the result plus a few MB.
    """
    with open_input(path) as (source, fh, size):
        layout = _read_layout(source, fh, size)
        check_size(layout.size, max_bytes)
        fh.seek(layout.data_start)

        def fetch(count: int) -> np.ndarray:
            try:
                arr = np.fromfile(fh, dtype=layout.dtype, count=count)
            except OSError as exc:
                raise InputError(source, "file", exc.strerror or str(exc)) from None
            if arr.size != count:
                raise InputError(source, "FRAMES", "file truncated while reading (was it being written?)")
            return arr

        data = _demux(layout, fetch)
    return _history(layout, data)
