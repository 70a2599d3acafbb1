"""Time-history files by extension, the length guard, and the check of a target against a rig.

The top of the file layer (it imports :mod:`.rpc3` and :mod:`.csvio`, which import neither it
nor each other):

* ``.rsp``, ``.tim``, ``.drv``, ``.rpc``: RPC III (:mod:`.rpc3`); ``.drv`` is written with
  ``TIME_TYPE DRIVE``; :func:`write_drive` writes a drive with per-channel full scale;
* ``.csv``: CSV (:mod:`.csvio`).

Every write streams to a temporary file in the destination's directory that is renamed into
place (:mod:`.atomic`), so a reader never sees a half-written file.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import numpy as np

from . import csvio, rpc3
from .records import InputError, RecordSize, TimeHistory, check_size, plain
from .rpc3 import ClipReport, write_drive

__all__ = ["CSV_SUFFIXES", "RPC3_SUFFIXES", "ClipReport", "check_against_rig", "check_length", "read_time_history",
           "record_size", "write_drive", "write_time_history"]

RPC3_SUFFIXES = (".rsp", ".tim", ".drv", ".rpc")
CSV_SUFFIXES = (".csv",)


def _suffix(path: str) -> str:
    return os.path.splitext(path)[1].lower()


def _unknown(source: str, suffix: str) -> InputError:
    return InputError(source, "file", f"unknown extension {suffix or '(none)'!r} "
                      f"(expected {', '.join(RPC3_SUFFIXES + CSV_SUFFIXES)})")


def _check_stated_rate(th_rate: float, sample_rate: float | None, source: str) -> None:
    if sample_rate is not None and not math.isclose(th_rate, sample_rate, rel_tol=1e-6):
        raise InputError(source, "sample_rate",
                         f"file is sampled at {plain(th_rate)} Hz, {plain(sample_rate)} Hz was stated")


def read_time_history(path: str | os.PathLike[str], sample_rate: float | None = None,
                      max_bytes: int | None = None) -> TimeHistory:
    """Read a time history, choosing the format by extension.

    Parameters
    ----------
    path : str or path-like
        ``.rsp``/``.tim``/``.drv``/``.rpc`` (RPC III) or ``.csv``.
    sample_rate : float, optional
        Used for CSV files without a time column (and checked against one if there is); for
        RPC III files the header's ``DELTA_T`` rules and ``sample_rate`` must agree with it.
    max_bytes : int, optional
        Length guard: refuse (``InputError``, field ``length``) a record whose float64 size
        exceeds it, before allocating it (RPC III: from the header alone).

    Returns
    -------
    TimeHistory
        The record; ``source`` is the path.
    """
    source = os.fspath(path)
    suffix = _suffix(source)
    if suffix in RPC3_SUFFIXES:
        th = rpc3.read_rpc3(source, max_bytes=max_bytes)
        _check_stated_rate(th.sample_rate, sample_rate, source)
        return th
    if suffix in CSV_SUFFIXES:
        return csvio.read_csv(source, sample_rate, max_bytes=max_bytes)
    raise _unknown(source, suffix)


def record_size(path: str | os.PathLike[str], sample_rate: float | None = None) -> RecordSize:
    """Size of the record in a file without reading its data (RPC III: header; CSV: a line count).

    Parameters
    ----------
    path : str or path-like
        As for :func:`read_time_history`.
    sample_rate : float, optional
        As for :func:`read_time_history`.

    Returns
    -------
    RecordSize
        Samples, channels, sample rate; ``.nbytes`` is the float64 size.
    """
    source = os.fspath(path)
    suffix = _suffix(source)
    if suffix in RPC3_SUFFIXES:
        size = rpc3.read_rpc3_layout(source).size
        _check_stated_rate(float(size.sample_rate or 0.0), sample_rate, source)
        return size
    if suffix in CSV_SUFFIXES:
        return csvio.csv_size(source, sample_rate)
    raise _unknown(source, suffix)


def check_length(record: TimeHistory | RecordSize, limit_bytes: int | None) -> None:
    """The length guard: InputError (field ``length``) if ``record`` exceeds ``limit_bytes`` as float64.

    Parameters
    ----------
    record : TimeHistory or RecordSize
        A record, or the size of one (:func:`record_size`, ``rpc3.read_rpc3_layout(p).size``).
    limit_bytes : int or None
        Largest samples x channels float64 record the caller can hold [bytes]; None: no limit.

    Raises
    ------
    InputError
        One line: samples, channels, seconds, the size and the limit.
    """
    check_size(record.size if isinstance(record, TimeHistory) else record, limit_bytes)


def write_time_history(path: str | os.PathLike[str], th: TimeHistory, **kwargs: object) -> ClipReport | None:
    """Write ``th`` atomically in the format given by the extension, streaming.

    Parameters
    ----------
    path : str or path-like
        Destination; ``.drv`` gets ``TIME_TYPE DRIVE``, other RPC III suffixes ``RESPONSE``.
    th : TimeHistory
        The record.
    **kwargs
        To :func:`.rpc3.write_rpc3` (``data_type="FLOATING_POINT"`` or ``"SHORT_INTEGER"``,
        ``full_scale``, ``on_clip``, ``time_type``, ...) or :func:`.csvio.write_csv`
        (``time_column``).

    Returns
    -------
    ClipReport or None
        For RPC III, what was beyond each channel's full scale; None for CSV.
    """
    target = os.fspath(path)
    suffix = _suffix(target)
    if suffix in RPC3_SUFFIXES:
        return rpc3.write_rpc3(target, th, **kwargs)  # type: ignore[arg-type]
    if suffix in CSV_SUFFIXES:
        csvio.write_csv(target, th, **kwargs)  # type: ignore[arg-type]
        return None
    raise _unknown(target, suffix)


def _names(items: Sequence[str]) -> str:
    return ", ".join(repr(s) for s in items)


def _rig_order(th: TimeHistory, rig: list[str], mapping: Mapping[str, str]) -> list[int]:
    """Index of the target channel for each rig channel; InputError naming what does not match."""
    source = th.source
    if len(set(rig)) != len(rig):
        raise InputError(source, "channels", f"rig channel names are not unique: {_names(rig)}")
    unknown = [k for k in mapping if k not in th.channel_names]
    if unknown:
        raise InputError(source, "channels", f"mapping names target channel(s) {_names(unknown)} "
                         f"not in the target ({_names(th.channel_names)})")
    renamed = [mapping.get(n, n) for n in th.channel_names]
    dupes = sorted({n for n in renamed if renamed.count(n) > 1})
    if dupes:
        raise InputError(source, "channels", f"more than one target channel maps to {_names(dupes)}")
    missing = [r for r in rig if r not in renamed]
    extra = [n for n in renamed if n not in rig]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"rig channel(s) {_names(missing)} not in the target")
        if extra:
            parts.append(f"target channel(s) {_names(extra)} not on the rig")
        raise InputError(source, "channels", f"{th.num_channels} target channel(s) for {len(rig)} rig "
                         f"channel(s): {'; '.join(parts)}; give a mapping {{target_name: rig_name}}")
    return [renamed.index(r) for r in rig]


def check_against_rig(th: TimeHistory, channel_names: Sequence[str], sample_rate: float,
                      mapping: Mapping[str, str] | None = None) -> TimeHistory:
    """Return ``th`` with its channels in the rig's order, or raise InputError.

    Parameters
    ----------
    th : TimeHistory
        The target.
    channel_names : sequence of str
        The rig's response channels.
    sample_rate : float
        The rig's sample rate [Hz]; the target's must equal it (relative tolerance 1e-6).
    mapping : mapping, optional
        ``{target_name: rig_name}`` renames target channels first (names not in it keep their
        own); otherwise channels are matched by name, exactly.

    Returns
    -------
    TimeHistory
        The target with exactly the rig's channels, in the rig's order (``th`` itself when the
        order is already the rig's).  Errors name the target's file and the field ``channels``
        or ``sample_rate``.
    """
    source = th.source
    rig = [str(c) for c in channel_names]
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise InputError(source, "sample_rate", f"rig sample rate must be positive, got {plain(sample_rate)}")
    if not math.isclose(th.sample_rate, sample_rate, rel_tol=1e-6):
        raise InputError(source, "sample_rate",
                         f"target is sampled at {plain(th.sample_rate)} Hz, the rig runs at {plain(sample_rate)} Hz")
    order = _rig_order(th, rig, dict(mapping or {}))
    if order == list(range(th.num_channels)) and list(th.channel_names) == rig:
        return th
    return TimeHistory(data=np.ascontiguousarray(th.data[:, order]), sample_rate=th.sample_rate,
                       channel_names=tuple(rig), units=tuple(th.units[i] for i in order), source=source)
