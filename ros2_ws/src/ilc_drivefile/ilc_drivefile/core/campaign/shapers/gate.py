"""The nonlinearity gate: from the first step's pair, whether the rig answers its target level nonlinearly.

The initial playout and the planned first step both drive along Z r (at 10 % and at full
level), so on a linear rig each band of the first step's response is a complex multiple of the
initial one's. :func:`nonlinearity_index` measures, per channel, the share of the first step's
response that is not (with the first step's shape correction as a second regressor, Z e_s
answering about e_s). The rig counts as nonlinear when some channel's index reaches
``threshold``: on the linear rigs of the zoo (also with a sharp mode, whose ringing makes window
ratios vary without any time variation) the index is at the noise (0.5-3 %), on every
suspension and vehicle rig 14-44 % in the worst channel. The shapers that need a nonlinear rig
(window, channel and band channel gains) read the verdict from the pair (``pair.notes["nonlinear"]``).
A campaign started from a given drive has no planned first step: it is never called nonlinear.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..checks import check, finite
from ..context import CampaignContext
from ..pair import Pair
from ..state import CampaignState
from .base import Shaper, ShaperOptions


@dataclass(frozen=True)
class NonlinearityGateOptions(ShaperOptions):
    """``threshold``: the least index (0..1) in some response channel for the rig to count as nonlinear."""

    threshold: float = 0.1

    part = "nonlinearity-gate"
    requires = ("band-gains", "initial-estimate")

    def __post_init__(self) -> None:
        check(f"qnilc.{self.part}.threshold", finite(self.threshold) and 0 <= self.threshold <= 1, self.threshold)


@dataclass
class NonlinearityGateMemory:
    index: Optional[np.ndarray] = None          # per response channel, from the first step's pair


class NonlinearityGate(Shaper):
    """Measures the index on the first step's pair and tells later shapers the verdict."""

    Memory = NonlinearityGateMemory

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        mem = self.memory(state)
        if pair.planned and self.gains.lines > 0:
            mem.index = self._index(pair)
        pair.notes["nonlinear"] = mem.index is not None and float(np.max(mem.index)) >= self.opt.threshold
        if mem.index is not None:
            pair.notes["nonlinearity_index"] = float(np.max(mem.index))

    def _index(self, pair: Pair) -> np.ndarray:
        """Y0 = R - E0 and Y1 = Y0 + DY on the bands' lines, from the pair's spectra, a channel at a time."""
        band = self.gains.band_index
        assert band is not None
        target, error, change = pair.target_lines(), pair.error_lines(), pair.change_lines()
        shape = pair.notes.get("shape_lines")
        index = np.zeros(change.shape[1])
        for c in range(change.shape[1]):
            initial = target[:, c] - error[:, c]
            dy = change[:, c]
            s = shape[:, c:c + 1] if shape is not None else None
            index[c] = nonlinearity_index(initial[:, None], (initial + dy)[:, None], band, s)[0]
        return index


def nonlinearity_index(initial_lines: np.ndarray, first_lines: np.ndarray, band_index: np.ndarray,
                       shape_lines: Optional[np.ndarray] = None) -> np.ndarray:
    """Per channel, the share of the first step's response that is not linear in the initial playout's.

    Both playouts drive along the same direction (u0 = level Z r, u1 = u0 + G_b Z r with one
    complex gain G_b per band b), so on a linear rig Y1 = c_b Y0 on every line of band b. The
    index is sqrt(sum_b min_c ||Y1 - c Y0||^2_b / sum_b ||Y1||^2_b) per channel (the least-squares
    complex c per channel and band): 0 for a linear, noise-free rig. With the first step's
    shape correction (``InitialShapeOptions.share``: u1 also holds a share of Z e_s) the least
    squares take E_s as a second regressor, Y1 ~ c Y0 + c' E_s per channel and band (Z e_s
    answers about e_s, as modelled).

    Parameters
    ----------
    initial_lines, first_lines : ndarray
        Y0 and Y1, the spectra (``rfft`` lines x channels) of the initial playout's and the
        first step's responses on at least the bands' lines.
    band_index : ndarray
        The band of each of those lines (-1: none), as the band gains use
        (:func:`~ilc_drivefile.core.stepgains.band_lines`); longer than the spectra is allowed.
    shape_lines : ndarray, optional
        E_s on the same lines (lines x channels), when the first step held a shape correction.

    Returns
    -------
    ndarray
        Channels, in [0, 1].
    """
    lines = min(initial_lines.shape[0], first_lines.shape[0], np.asarray(band_index).shape[0])
    if shape_lines is not None:
        lines = min(lines, shape_lines.shape[0])
    bands = np.asarray(band_index)[:lines]
    y0, y1 = initial_lines[:lines], first_lines[:lines]
    residual = np.zeros(y1.shape[1])
    total = np.zeros(y1.shape[1])
    for b in range(int(bands.max(initial=-1)) + 1):
        sel = bands == b
        power1 = np.einsum("lc,lc->c", y1[sel].conj(), y1[sel]).real
        total += power1
        cross = np.einsum("lc,lc->c", y0[sel].conj(), y1[sel])
        power0 = np.einsum("lc,lc->c", y0[sel].conj(), y0[sel]).real
        explained = np.where(power0 > 0, np.abs(cross) ** 2 / np.where(power0 > 0, power0, 1.0), 0.0)
        if shape_lines is not None:               # two regressors: the normal equations' 2 x 2 Gram matrix
            es = shape_lines[:lines][sel]
            g01 = np.einsum("lc,lc->c", y0[sel].conj(), es)
            g11 = np.einsum("lc,lc->c", es.conj(), es).real
            h1 = np.einsum("lc,lc->c", es.conj(), y1[sel])
            det = power0 * g11 - np.abs(g01) ** 2
            ok = det > 1e-12 * np.maximum(power0 * g11, 1e-300)
            safe = np.where(ok, det, 1.0)
            # h^H G^-1 h with G = [[p0, g01], [conj g01, g11]], h = [cross, h1]
            both = (g11 * np.abs(cross) ** 2 + power0 * np.abs(h1) ** 2
                    - 2.0 * np.real(np.conj(cross) * g01 * h1)) / safe
            alone = np.where(g11 > 0, np.abs(h1) ** 2 / np.where(g11 > 0, g11, 1.0), 0.0)
            explained = np.where(ok, both, np.maximum(explained, alone))
        residual += power1 - explained
    return np.where(total > 0, np.sqrt(np.maximum(residual, 0.0) / np.where(total > 0, total, 1.0)), 0.0)
