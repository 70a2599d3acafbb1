"""What the parts of one QNILC step share: the played pair and its spectra, the error being shaped.

:class:`Pair` is one played step, from (u_k, y_k) to (u_k + s, y_{k+1}) — or the initial
playout, a step from rest along Z r — with the spectra its parts take of it, each made once
and kept only as long as the step (the gain rule measures on them, the error shapers learn
from them, Broyden's update takes dy from them). It also carries what an earlier part of the
step tells a later one (:attr:`Pair.notes`). :class:`ShapedError` is the error a step's
direction is made from while the shapers scale it; :class:`FirstStep` the planned first step
that the initial playout's parts add to.

Records are samples x channels, spectra ``rfft`` lines x channels (complex128).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from ..ilc import BandScale, TrackingError
from ..spectra import inband_spectrum, line_power
from .context import CampaignContext


class Pair:
    """One played pair and the spectra its parts share (made when first asked for).

    Parameters
    ----------
    ctx : CampaignContext
        The campaign's frame (target, taper, weights).
    error : TrackingError or ndarray
        e = r - y_k on the played record (for the initial pair: the target, played length).
    change : ndarray
        dy = y_{k+1} - y_k (for the initial pair: y0, the answer to u0 = level Z r).
    lines : int
        The in-band lines the parts use (the gain bands' lines; 0 for a gain without bands).
    planned : bool
        The pair of the planned first step (along Z r, from the initial playout).
    initial : bool
        The initial pair itself (``error`` is the target: its spectrum is the context's).
    played : ndarray, optional
        The gains the step played along its direction.
    shaped : tuple of str
        The error shapers that scaled the error the step's direction was made from.
    """

    def __init__(self, ctx: CampaignContext, error: "TrackingError | np.ndarray", change: np.ndarray, lines: int,
                 *, planned: bool = False, initial: bool = False, played: Optional[np.ndarray] = None,
                 shaped: tuple[str, ...] = ()) -> None:
        self.ctx = ctx
        self.error = error
        self.change = change
        self.lines = int(lines)
        self.planned = planned
        self.initial = initial
        self.played = played
        self.shaped = shaped
        self.notes: dict[str, Any] = {}          # what earlier parts of the step tell later ones
        self._change_lines: Optional[np.ndarray] = None
        self._error_lines: Optional[np.ndarray] = None
        self._target_lines: Optional[np.ndarray] = None
        self._change_power: Optional[np.ndarray] = None

    def change_lines(self, lines: Optional[int] = None) -> np.ndarray:
        """DY on the first ``lines`` lines (default :attr:`lines`)."""
        n = self.lines if lines is None else int(lines)
        if self._change_lines is None or self._change_lines.shape[0] < n:
            self._change_lines = inband_spectrum(self.change, n)
        return self._change_lines[:n]

    def error_lines(self) -> np.ndarray:
        """E on :attr:`lines` lines (made a channel at a time: no record-sized copy of e)."""
        if self._error_lines is None:
            self._error_lines = self.target_lines() if self.initial else inband_spectrum(self.error, self.lines)
        return self._error_lines

    def target_lines(self) -> np.ndarray:
        """R, the played-length target's spectrum on :attr:`lines` lines."""
        if self._target_lines is None:
            self._target_lines = self.ctx.target_lines(self.lines)
        return self._target_lines

    def change_power(self) -> np.ndarray:
        """Per channel, |DY|^2 summed over every line of the record (Parseval, no transform)."""
        if self._change_power is None:
            self._change_power = line_power(self.change)
        return self._change_power

    def error_columns(self, cols: slice) -> np.ndarray:
        """e[:, cols] as a new array."""
        if isinstance(self.error, TrackingError):
            return self.error.columns(cols)
        return np.array(self.error[:, cols])


@dataclass
class ShapedError:
    """The error a step's direction d = Z e is made from, as the error shapers leave it:
    ``samples`` (scaled in place per window and channel) and ``band_scale`` (its spectrum's
    scale per band and channel before Z, or None)."""

    samples: np.ndarray
    band_scale: Optional[BandScale] = None


@dataclass
class FirstStep:
    """The planned first step, from the initial pair: ``direction`` (d0 = Z r, tapered; parts
    may add to it), the gains it plays from u0 (``gains``), the same along Z r (``equivalent``),
    and the gains as the initial pair measured them (``measured``, before the trust)."""

    pair: Pair
    direction: np.ndarray
    gains: np.ndarray
    equivalent: np.ndarray
    measured: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)
