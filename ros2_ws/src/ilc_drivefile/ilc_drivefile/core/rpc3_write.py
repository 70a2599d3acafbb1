"""RPC III writer: streaming, atomic, per-channel full scale and a clipping report for drives.

Writes the layout described in :mod:`.rpc3_header`: the header, then the groups a chunk at a
time through :func:`.atomic.atomic_open`, so that a long record is never held twice in memory.
Drives: :func:`write_drive` writes ``TIME_TYPE DRIVE``; with ``SHORT_INTEGER`` and the rig's
drive limits as ``full_scale`` each channel gets ``SCALE = full_scale / 32752`` and samples
beyond the full scale are clipped *and reported* (:class:`ClipReport`), never silently.
"""
from __future__ import annotations

import datetime as _dt
import io
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import BinaryIO, Union

import numpy as np

from .atomic import atomic_open
from .records import InputError, TimeHistory, plain
from .rpc3_header import DATA_TYPES, INT_FULL_SCALE, MAX_CHANNELS, build_header

#: Raw bytes read at a time (whole groups, at least one); writing formats 4x that as float64.
CHUNK_BYTES = 1 << 20
TIME_TYPE_BY_SUFFIX = {".drv": "DRIVE", ".rsp": "RESPONSE", ".tim": "RESPONSE", ".rpc": "RESPONSE"}
_FLOAT32_MAX = float(np.finfo(np.float32).max)
#: A full scale: one number for every channel, one per channel, or {channel name: value}.
FullScale = Union[float, Sequence[float], Mapping[str, float], np.ndarray]


# --------------------------------------------------------------------------------------------
# full scale and clipping
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ChannelClip:
    """One channel of a :class:`ClipReport`.

    Attributes
    ----------
    name : str
        The channel.
    full_scale : float or None
        The drive limit [engineering units]; None when none was given.
    peak : float
        max |value| of the record.
    over_full_scale : int
        Samples beyond the full scale (SHORT_INTEGER: clipped to it in the file, beyond half a
        count; FLOATING_POINT: stored as they are).
    """

    name: str
    full_scale: float | None
    peak: float
    over_full_scale: int


@dataclass(frozen=True)
class ClipReport:
    """What :func:`write_rpc3` / :func:`write_drive` did to the values of each channel.

    Attributes
    ----------
    path : str
        The file written.
    data_type : str
        ``SHORT_INTEGER`` or ``FLOATING_POINT``.
    channels : tuple of ChannelClip
        One per channel, in file order.
    """

    path: str
    data_type: str
    channels: tuple[ChannelClip, ...]

    @property
    def over(self) -> tuple[ChannelClip, ...]:
        """The channels with samples beyond their full scale."""
        return tuple(c for c in self.channels if c.over_full_scale)

    @property
    def clipped(self) -> bool:
        """True when the file holds clipped values (SHORT_INTEGER beyond full scale)."""
        return self.data_type == "SHORT_INTEGER" and bool(self.over)

    def summary(self) -> str:
        """One line: which channels exceed their full scale, by how many samples and how far.

        Returns
        -------
        str
            ``path: N channel(s) clipped: 'name' k sample(s), peak P vs full scale F; ...``.
        """
        if not self.over:
            return f"{self.path}: no channel beyond its full scale"
        verb = "clipped" if self.clipped else "beyond full scale (stored unclipped)"
        parts = [f"{c.name!r} {c.over_full_scale} sample(s), peak {plain(c.peak)} vs full scale "
                 f"{plain(c.full_scale or 0.0)}" for c in self.over]
        return f"{self.path}: {len(parts)} channel(s) {verb}: " + "; ".join(parts)


def _full_scales(th: TimeHistory, full_scale: FullScale | None, source: str) -> np.ndarray | None:
    """Per-channel full scale as an array, or None; InputError unless positive, finite, one per channel."""
    if full_scale is None:
        return None
    if isinstance(full_scale, Mapping):
        missing = [n for n in th.channel_names if n not in full_scale]
        if missing:
            raise InputError(source, "full_scale", f"no full scale for channel(s) {', '.join(map(repr, missing))}")
        values = np.array([float(full_scale[n]) for n in th.channel_names])
    elif np.ndim(full_scale) == 0:
        values = np.full(th.num_channels, float(full_scale))  # type: ignore[arg-type]
    else:
        values = np.asarray(full_scale, dtype=np.float64).ravel()
    if values.shape != (th.num_channels,):
        raise InputError(source, "full_scale", f"{values.size} value(s) for {th.num_channels} channel(s)")
    bad = ~(np.isfinite(values) & (values > 0))
    if bad.any():
        c = int(np.argmax(bad))
        raise InputError(source, "full_scale",
                         f"channel {th.channel_names[c]!r}: must be positive and finite, got {plain(values[c])}")
    return values


def short_integer_scales(data: np.ndarray, full_scale: int = INT_FULL_SCALE) -> np.ndarray:
    """Per-channel scales (engineering units per count) for SHORT_INTEGER storage from the peaks.

    Parameters
    ----------
    data : numpy.ndarray
        samples x channels.
    full_scale : int
        The count given to each channel's peak.

    Returns
    -------
    numpy.ndarray
        ``max|x| / full_scale``: uses the whole int16 range, the quantisation error is at most
        ``scale / 2`` = max|x| / 65504 per channel.  An all-zero channel gets scale 1.
    """
    peak = _peaks(np.asarray(data, dtype=np.float64))
    return np.where(peak > 0, peak / full_scale, 1.0)


def _peaks(data: np.ndarray) -> np.ndarray:
    """max |x| per channel without a full-size temporary."""
    return np.maximum(data.max(axis=0), -data.min(axis=0))


def _counts(block: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """int16 counts of a block: rint(x / scale), clipped to +-INT_FULL_SCALE."""
    return np.clip(np.rint(block / scales), -INT_FULL_SCALE, INT_FULL_SCALE).astype("<i2")


def _over(data: np.ndarray, limits: np.ndarray, rows: int = 1 << 16) -> np.ndarray:
    """Per channel, how many samples have |x| > limit (in row blocks)."""
    total = np.zeros(data.shape[1], dtype=np.int64)
    for r0 in range(0, data.shape[0], rows):
        total += (np.abs(data[r0:r0 + rows]) > limits).sum(axis=0)
    return total


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Plan:
    """What the writer needs: header bytes, scales, the report, the frame/group shape."""

    header: bytes
    data_type: str
    scales: np.ndarray
    pts_per_group: int
    groups: int
    report: ClipReport


def _check_float32(th: TimeHistory, source: str, lower: np.ndarray, upper: np.ndarray) -> None:
    big = (upper > _FLOAT32_MAX) | (lower < -_FLOAT32_MAX)
    if big.any():
        c = int(np.argmax(big))
        i = int(np.argmax(np.abs(th.data[:, c]) > _FLOAT32_MAX))
        raise InputError(source, f"DESC.CHAN_{c + 1}",
                         f"value {plain(th.data[i, c])} at sample {i} does not fit in float32")


def _params(th: TimeHistory, plan: dict[str, object], scales: np.ndarray, lower: np.ndarray,
            upper: np.ndarray) -> list[tuple[str, object]]:
    channels = th.num_channels
    params: list[tuple[str, object]] = [
        ("FILE_TYPE", "TIME_HISTORY"), ("TIME_TYPE", plan["time_type"]), ("DATE", plan["date"]),
        ("OPERATION", plan["operation"]), ("DELTA_T", 1.0 / th.sample_rate), ("CHANNELS", channels),
        ("PTS_PER_FRAME", plan["ppf"]), ("PTS_PER_GROUP", plan["ppg"]), ("FRAMES", plan["frames"]),
        ("SAMPLES", th.num_samples), ("DATA_TYPE", plan["data_type"]), ("INT_FULL_SCALE", INT_FULL_SCALE),
        ("BYPASS_FILTER", 0), ("HALF_FRAMES", 0), ("REPEATS", 1), ("PARTITIONS", 1), ("PART.CHAN_1", 1),
        ("PART.NCHAN_1", channels),
    ]
    for c in range(channels):
        k = c + 1
        params += [(f"DESC.CHAN_{k}", th.channel_names[c]), (f"UNITS.CHAN_{k}", th.units[c]),
                   (f"SCALE.CHAN_{k}", float(scales[c])), (f"LOWER_LIMIT.CHAN_{k}", float(lower[c])),
                   (f"UPPER_LIMIT.CHAN_{k}", float(upper[c])), (f"MAP.CHAN_{k}", k)]
    return params


def _plan(th: TimeHistory, source: str, data_type: str, time_type: str, full_scale: FullScale | None,
          pts_per_frame: int, pts_per_group: int, operation: str, date: str | None) -> _Plan:
    """Check the arguments and the values, choose the scales, build the header and the report."""
    data_type = data_type.upper()
    if data_type not in DATA_TYPES:
        raise InputError(source, "DATA_TYPE", f"unknown data type {data_type!r} (SHORT_INTEGER or FLOATING_POINT)")
    if pts_per_frame < 1 or pts_per_group < pts_per_frame or pts_per_group % pts_per_frame:
        raise InputError(source, "PTS_PER_GROUP", f"{pts_per_group} is not a positive multiple of "
                         f"PTS_PER_FRAME={pts_per_frame}")
    n, channels = th.data.shape
    if channels > MAX_CHANNELS:
        raise InputError(source, "CHANNELS", f"{channels} channels, at most {MAX_CHANNELS}")
    limits = _full_scales(th, full_scale, source)
    lower, upper = th.data.min(axis=0), th.data.max(axis=0)
    peak = np.maximum(upper, -lower)
    if data_type == "SHORT_INTEGER":
        scales = np.where(peak > 0, peak / INT_FULL_SCALE, 1.0) if limits is None else limits / INT_FULL_SCALE
        over = np.zeros(channels, dtype=np.int64) if limits is None else _over(th.data, (INT_FULL_SCALE + 0.5) * scales)
    else:
        _check_float32(th, source, lower, upper)
        # the header states the extremes of the data as stored (float32): reproducible wherever the data is
        lower, upper = lower.astype(np.float32).astype(np.float64), upper.astype(np.float32).astype(np.float64)
        scales = np.ones(channels)
        over = np.zeros(channels, dtype=np.int64) if limits is None else _over(th.data, limits)
    report = ClipReport(source, data_type, tuple(
        ChannelClip(th.channel_names[c], None if limits is None else float(limits[c]), float(peak[c]), int(over[c]))
        for c in range(channels)))
    frames = -(-n // pts_per_frame)
    groups = -(-(frames * pts_per_frame) // pts_per_group)
    fields = {"time_type": time_type.upper(), "operation": operation, "ppf": pts_per_frame, "ppg": pts_per_group,
              "frames": frames, "data_type": data_type,
              "date": _dt.datetime.now().strftime("%d-%b-%Y %H:%M:%S") if date is None else date}
    header = build_header(_params(th, fields, scales, lower, upper), source)
    return _Plan(header, data_type, scales, pts_per_group, groups, report)


def _body(th: TimeHistory, plan: _Plan) -> Iterator[bytes]:
    """The data, a chunk of whole groups at a time; the last group padded with the last value."""
    data = th.data
    n, channels = data.shape
    ppg = plan.pts_per_group
    step = max(1, 4 * CHUNK_BYTES // (ppg * channels * 8))   # float64 temporaries of ~4 MB
    for g0 in range(0, plan.groups, step):
        g1 = min(plan.groups, g0 + step)
        block = data[g0 * ppg:min(n, g1 * ppg)]
        if plan.data_type == "SHORT_INTEGER":
            values = _counts(block, plan.scales)
        else:
            values = block.astype("<f4")
        rows = (g1 - g0) * ppg
        if values.shape[0] < rows:  # the last chunk: pad with the channel's last value
            pad = np.empty((rows, channels), dtype=values.dtype)
            pad[:values.shape[0]] = values
            pad[values.shape[0]:] = values[-1]
            values = pad
        # groups x channels x points: each group holds all points of channel 1, then channel 2, ...
        yield values.reshape(g1 - g0, ppg, channels).transpose(0, 2, 1).tobytes()


def _stream(fh: BinaryIO, th: TimeHistory, plan: _Plan) -> None:
    fh.write(plan.header)
    for chunk in _body(th, plan):
        fh.write(chunk)


def encode_rpc3(th: TimeHistory, *, data_type: str = "FLOATING_POINT", time_type: str = "RESPONSE",
                full_scale: FullScale | None = None, pts_per_frame: int = 256, pts_per_group: int = 2048,
                operation: str = "ilc_drivefile", date: str | None = None, source: str | None = None) -> bytes:
    """Encode ``th`` as the bytes of an RPC III TIME_HISTORY file (little endian), in memory.

    Parameters
    ----------
    th : TimeHistory
        The record.
    data_type : str
        ``FLOATING_POINT`` (float32) or ``SHORT_INTEGER`` (int16 with per-channel scales).
    time_type : str
        ``TIME_TYPE`` (``RESPONSE``, ``DRIVE``, ...).
    full_scale : float, sequence, mapping or None
        SHORT_INTEGER: the count 32752 stands for it (``SCALE = full_scale / 32752``), values
        beyond are clipped; None: each channel's peak.  See :func:`write_rpc3`.
    pts_per_frame, pts_per_group : int
        Frame and group size; the last frame and group are padded with the channel's last value
        and ``SAMPLES`` records the true length.
    operation, date : str
        ``OPERATION`` and ``DATE`` header values (date default: now).
    source : str, optional
        Names the destination in error messages (default ``th.source``).

    Returns
    -------
    bytes
        The file.  For long records use :func:`write_rpc3`, which streams to the file.
    """
    src = th.source if source is None else source
    plan = _plan(th, src, data_type, time_type, full_scale, pts_per_frame, pts_per_group, operation, date)
    out = io.BytesIO()
    _stream(out, th, plan)
    return out.getvalue()


def write_rpc3(path: str | os.PathLike[str], th: TimeHistory, *, data_type: str = "FLOATING_POINT",
               time_type: str | None = None, full_scale: FullScale | None = None, on_clip: str = "report",
               pts_per_frame: int = 256, pts_per_group: int = 2048, operation: str = "ilc_drivefile",
               date: str | None = None) -> ClipReport:
    """Write ``th`` to ``path`` as RPC III, streaming, atomically (:func:`.atomic.atomic_open`).

    Parameters
    ----------
    path : str or path-like
        Destination.
    th : TimeHistory
        The record.
    data_type : str
        ``FLOATING_POINT`` or ``SHORT_INTEGER``.
    time_type : str, optional
        Default from the suffix: ``DRIVE`` for ``.drv``, else ``RESPONSE``.
    full_scale : float, sequence, mapping or None
        Per-channel full scale (one value for all, one per channel, or ``{name: value}``).
        SHORT_INTEGER: ``SCALE.CHAN_n = full_scale / 32752`` and samples beyond are clipped;
        FLOATING_POINT: stored as they are.  Either way they are counted in the report.
    on_clip : str
        ``"report"``: write and report; ``"refuse"``: InputError (field ``DESC.CHAN_n``) and
        nothing written when a sample is beyond its full scale.
    pts_per_frame, pts_per_group, operation, date
        See :func:`encode_rpc3`.

    Returns
    -------
    ClipReport
        Per channel: full scale, peak, samples beyond the full scale.
    """
    target = os.fspath(path)
    if on_clip not in ("report", "refuse"):
        raise ValueError(f"on_clip must be 'report' or 'refuse', got {on_clip!r}")
    if time_type is None:
        time_type = TIME_TYPE_BY_SUFFIX.get(os.path.splitext(target)[1].lower(), "RESPONSE")
    plan = _plan(th, target, data_type, time_type, full_scale, pts_per_frame, pts_per_group, operation, date)
    if on_clip == "refuse" and plan.report.over:
        c = plan.report.over[0]
        k = th.channel_names.index(c.name) + 1
        raise InputError(target, f"DESC.CHAN_{k}", f"channel {c.name!r} has {c.over_full_scale} sample(s) beyond "
                         f"its full scale {plain(c.full_scale or 0.0)} (peak {plain(c.peak)}); nothing written")
    with atomic_open(target) as fh:
        _stream(fh, th, plan)
    return plan.report


def write_drive(path: str | os.PathLike[str], th: TimeHistory, *, data_type: str = "FLOATING_POINT",
                full_scale: FullScale | None = None, on_clip: str = "report", pts_per_frame: int = 256,
                pts_per_group: int = 2048, operation: str = "ilc_drivefile", date: str | None = None) -> ClipReport:
    """Write a drive file a rig controller plays: RPC III with ``TIME_TYPE DRIVE``.

    Parameters
    ----------
    path : str or path-like
        Destination (normally ``.drv``).
    th : TimeHistory
        The drive, in the drive channels' engineering units.
    data_type : str
        ``FLOATING_POINT`` or ``SHORT_INTEGER``.
    full_scale : float, sequence, mapping or None
        The rig's drive limits per channel: count 32752 = full scale for SHORT_INTEGER.
    on_clip : str
        ``"report"`` or ``"refuse"`` (see :func:`write_rpc3`).
    pts_per_frame, pts_per_group, operation, date
        See :func:`encode_rpc3`.

    Returns
    -------
    ClipReport
        Samples beyond the full scale per channel (clipped in a SHORT_INTEGER file).
    """
    return write_rpc3(path, th, data_type=data_type, time_type="DRIVE", full_scale=full_scale, on_clip=on_clip,
                      pts_per_frame=pts_per_frame, pts_per_group=pts_per_group, operation=operation, date=date)
