"""Decimated frames for Foxglove's timeline plots: a min/max envelope of a playout.

A playout of ``n`` samples becomes ``2 * ceil(n / b)`` frames: each bucket of ``b`` samples
gives two frames, holding per channel the bucket's minimum and maximum in the order they
occur, stamped at the bucket's first and middle sample. Peaks (what damage depends on) are
kept, nothing aliases, and the Plot panel draws the envelope. ``b`` is the smallest bucket
that keeps the frame rate at or below ``max_rate_hz`` frames per second of record; at
``b = 1`` the frames are the samples themselves. Pure numpy.
"""
from __future__ import annotations

import math

import numpy as np

DEFAULT_MAX_RATE_HZ = 50.0


def bucket_size(sample_rate: float, max_rate_hz: float = DEFAULT_MAX_RATE_HZ) -> int:
    """The smallest bucket whose frame rate (``sample_rate`` for b = 1, ``2 sample_rate / b``
    above) is at most ``max_rate_hz``."""
    if max_rate_hz >= sample_rate:
        return 1
    return max(2, math.ceil(2.0 * sample_rate / max_rate_hz))


def envelope(data: np.ndarray, bucket: int) -> tuple[np.ndarray, np.ndarray]:
    """``(sample_positions, values)`` of the min/max frames of ``data`` (samples x channels).

    ``sample_positions`` (frames,) are the sample indices of the frames' stamps. ``data`` is
    not copied (the full buckets are a reshaped view).
    """
    data = np.asarray(data)
    n, c = data.shape
    if bucket <= 1 or n == 0:
        return np.arange(n, dtype=np.float64), data
    full = n // bucket
    parts = []
    if full:
        parts.append(_min_max(data[:full * bucket].reshape(full, bucket, c)))
    if n > full * bucket:
        parts.append(_min_max(data[full * bucket:][None, :, :]))
    values = np.concatenate(parts) if len(parts) > 1 else parts[0]
    starts = np.arange(values.shape[0] // 2) * bucket
    lengths = np.minimum(bucket, n - starts)
    pos = np.empty(values.shape[0])
    pos[0::2] = starts
    pos[1::2] = starts + lengths // 2
    return pos, values


def _min_max(x: np.ndarray) -> np.ndarray:
    """(buckets, b, c) -> (2 buckets, c): per bucket and channel the extremes in time order."""
    i_min = np.argmin(x, axis=1)
    i_max = np.argmax(x, axis=1)
    v_min = np.take_along_axis(x, i_min[:, None, :], axis=1)[:, 0, :]
    v_max = np.take_along_axis(x, i_max[:, None, :], axis=1)[:, 0, :]
    min_first = i_min <= i_max
    out = np.empty((2 * x.shape[0], x.shape[2]), dtype=x.dtype)
    out[0::2] = np.where(min_first, v_min, v_max)
    out[1::2] = np.where(min_first, v_max, v_min)
    return out
