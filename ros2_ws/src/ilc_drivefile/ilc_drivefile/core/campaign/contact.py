"""Contact windows: where a stop made the response change far larger than the model predicted.

A stiff stop reached at target level (a rebound or jounce bumper in contact for a few tenths
of a second at a few road events) makes the rig locally much stiffer than the identified,
small-amplitude model: in those windows the drive change Z e asks for is several times what
the force error needs, the step overshoots there, and since the overshoot is a few impacts
the band gains cannot correct it without slowing every other part of the record
(docs/convergence.md, "Where the default is behind"). From one played pair this module finds
such windows per response channel — the response change in a window is ``threshold`` times
(or more) what the step was predicted to change there, relative to the channel as a whole —
and returns the factor by which the next step's error is scaled there before Z (the drive
change becomes the local compliance's, not the free suspension's).

Only a channel where the evidence is clear is scaled: the windows are few (at most
``max_share`` of them), they carry more than the average window's predicted change, they
hold at least ``min_excess`` of the channel's unexplained response change, and outside them
the channel's response change is mostly what was predicted (squared coherence at least
``min_coherence``: not a channel at its noise floor). Elsewhere the factor is 1, so a rig without such contact
is driven exactly as without this rule.

Axis convention: records are samples x channels; window sums are windows x channels.
"""
from __future__ import annotations

import numpy as np

__all__ = ["window_length", "window_sums", "contact_scale", "scale_samples", "scale_in_place"]


def window_length(window_s: float, sample_rate: float) -> int:
    """Samples per window (at least 4)."""
    return max(4, int(round(float(window_s) * float(sample_rate))))


def window_sums(response_change: np.ndarray, predicted_change: np.ndarray,
                window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per window and channel: <dy, p>, <p, p> and <dy, dy> over whole windows.

    Parameters
    ----------
    response_change : ndarray
        dy = y_{k+1} - y_k, samples x channels.
    predicted_change : ndarray
        p, what the model predicted the step to change (same shape).
    window : int
        Samples per window; a last partial window is left out.

    Returns
    -------
    cross, predicted, measured : ndarray
        Each windows x channels.
    """
    n, m = response_change.shape
    nw = n // window
    d = np.asarray(response_change[:nw * window], dtype=np.float64).reshape(nw, window, m)
    p = np.asarray(predicted_change[:nw * window], dtype=np.float64).reshape(nw, window, m)
    return (np.einsum("wtc,wtc->wc", d, p), np.einsum("wtc,wtc->wc", p, p), np.einsum("wtc,wtc->wc", d, d))


def contact_scale(cross: np.ndarray, predicted: np.ndarray, measured: np.ndarray, *, threshold: float = 1.5,
                  max_share: float = 0.1, min_excess: float = 0.5, min_coherence: float = 0.5,
                  max_scale: float = 8.0) -> np.ndarray:
    """The next step's error scale per window and channel (1 outside contact windows).

    With a_c = sum_w <dy, p> / sum_w <p, p> the channel's own ratio of measured to predicted
    change, a window's local amplification is r_w = <dy, p>_w / (a_c <p, p>_w). A window is
    a contact window when r_w >= ``threshold`` and <p, p>_w exceeds the channel's mean
    window (a_c includes the contact windows, which makes the test conservative; measured
    against a_c over the other windows alone, more windows pass on the mild bump stops, and
    the playouts saved and lost there were a coin toss). A channel is scaled only when its
    contact windows are at most ``max_share`` of the windows, hold at least ``min_excess`` of ||dy - a_c p||^2, a_c > 0,
    and outside them its response change is what was predicted (squared coherence
    (sum <dy, p>)^2 / (sum <p, p> sum <dy, dy>) over the other windows at least
    ``min_coherence``: not a channel at its noise floor). There the scale is
    1 / min(r_w, ``max_scale``).

    Parameters
    ----------
    cross, predicted, measured : ndarray
        :func:`window_sums`, windows x channels.
    threshold, max_share, min_excess, min_coherence, max_scale : float
        The rule above.

    Returns
    -------
    ndarray
        Windows x channels, in [1 / max_scale, 1].
    """
    cross = np.asarray(cross, dtype=np.float64)
    predicted = np.asarray(predicted, dtype=np.float64)
    measured = np.asarray(measured, dtype=np.float64)
    scale = np.ones_like(cross)
    if cross.shape[0] == 0:
        return scale
    big = predicted > predicted.mean(axis=0, keepdims=True)

    def ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)

    a = ratio(cross.sum(axis=0), predicted.sum(axis=0))
    ok = (a[None, :] > 0) & (predicted > 0)
    local = np.where(ok, cross / np.where(ok, a[None, :] * predicted, 1.0), 1.0)       # r_w
    hot = (local >= threshold) & big & ok
    rest = ~hot
    excess = np.maximum(measured - 2.0 * a[None, :] * cross + (a ** 2)[None, :] * predicted, 0.0)  # ||dy - a p||^2_w
    held = (excess * hot).sum(axis=0) / np.maximum(excess.sum(axis=0), 1e-300)
    num, den, dd = (cross * rest).sum(axis=0), (predicted * rest).sum(axis=0), (measured * rest).sum(axis=0)
    coherence = ratio(num ** 2, den * dd)
    scaled = ((a > 0) & hot.any(axis=0) & (hot.mean(axis=0) <= max_share) & (held >= min_excess)
              & (coherence >= min_coherence))
    chosen = hot & scaled[None, :]
    scale[chosen] = 1.0 / np.minimum(local[chosen], float(max_scale))
    return scale


def scale_samples(scale: np.ndarray, num_samples: int, window: int) -> np.ndarray:
    """Per-window scales as per-sample ones: linear between window centres, held beyond.

    Parameters
    ----------
    scale : ndarray
        Windows x channels (:func:`contact_scale`).
    num_samples : int
        Samples of the record.
    window : int
        Samples per window.

    Returns
    -------
    ndarray
        Samples x channels.
    """
    nw, m = scale.shape
    if nw == 0:
        return np.ones((num_samples, m))
    centres = (np.arange(nw) + 0.5) * window
    t = np.arange(num_samples)
    out = np.ones((num_samples, m))
    for c in range(m):
        if np.any(scale[:, c] != 1.0):
            out[:, c] = np.interp(t, centres, scale[:, c])
    return out


def scale_in_place(x: np.ndarray, scale: np.ndarray, window: int) -> np.ndarray:
    """``x *= scale_samples(scale, len(x), window)`` a channel at a time, only where a channel's
    scale is not all 1: no record-sized array of scales (at 24 channels x 30 min, 177 MB each).

    Parameters
    ----------
    x : ndarray
        Samples x channels, float; changed in place.
    scale : ndarray
        Windows x channels.
    window : int
        Samples per window.

    Returns
    -------
    ndarray
        ``x``.
    """
    nw, m = scale.shape
    if nw == 0:
        return x
    centres = (np.arange(nw) + 0.5) * window
    t = np.arange(x.shape[0])
    for c in range(m):
        if np.any(scale[:, c] != 1.0):
            x[:, c] *= np.interp(t, centres, scale[:, c])
    return x
