"""The first step's shape correction: a share of what the initial playout shows beyond a gain per band.

The planned first step plays the complex gain per band alpha_b the initial 10 % pair measured
along Z r. What a gain per band leaves is the initial playout's *shape error*
e_s = r / alpha_b - y0 / level (:mod:`~ilc_drivefile.core.initialshape`: noise-weighted from
the floor read above the control band, bounded to each channel's target RMS): the model's
error line by line and between channels (on the full vehicle, how the rear longitudinal
forces answer the vertical drives). The first step also plays ``share`` x alpha x Z e_s (at
alpha, the level the rig is driven with). Its lines are left on the first step's pair
(``pair.notes["shape_lines"]``) for the nonlinearity gate, which regresses on them too.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ...ilc import line_matvec
from ...initialshape import noise_power_per_line, shape_error_lines
from ...spectra import line_power, record_from_lines
from ...stepgains import positive
from ..checks import check, finite
from ..context import CampaignContext
from ..pair import FirstStep, Pair
from ..state import CampaignState
from .base import Shaper, ShaperOptions


@dataclass(frozen=True)
class InitialShapeOptions(ShaperOptions):
    """``share``: the share of the initial playout's shape error the first step corrects, 0..1."""

    share: float = 0.4

    part = "initial-shape"
    requires = ("band-gains", "initial-estimate")

    def __post_init__(self) -> None:
        check(f"qnilc.{self.part}.share", finite(self.share) and 0 < self.share <= 1, self.share, "0 < share <= 1")


@dataclass
class InitialShapeMemory:
    shape_lines: Optional[np.ndarray] = None    # e_s of the planned first step, in-band lines x channels


class InitialShape(Shaper):
    """Adds ``share`` x alpha x Z e_s to the planned first step (module docstring)."""

    Memory = InitialShapeMemory

    def plan(self, ctx: CampaignContext, state: CampaignState, first: FirstStep) -> None:
        assert state.impedance is not None and self.gains.band_index is not None
        pair, band_index = first.pair, self.gains.band_index
        level, n, lines = ctx.initial_level, ctx.num_samples, self.gains.lines
        y0 = pair.change_lines()
        noise = noise_power_per_line(np.sum(np.abs(y0) ** 2, axis=0), pair.change_power(), n, lines)
        e_s = shape_error_lines(pair.target_lines(), y0, level, first.measured, band_index, noise,
                                line_power(pair.error))
        alpha, gains = first.equivalent, first.gains
        forwards = positive(gains) & (np.abs(gains) > 1e-6 * np.maximum(np.abs(alpha), 1e-300))
        ratio = np.where(forwards, self.opt.share * alpha / np.where(forwards, gains, 1.0), 0.0)
        z = state.impedance.lines
        k = min(z.shape[0], e_s.shape[0])                   # Z is zero above the control band
        band = band_index[:k]
        d_s = line_matvec(z[:k], e_s[:k].astype(z.dtype))   # Z E_s (eqs 13-14)
        d_s *= np.where(band >= 0, ratio[np.clip(band, 0, None)], 0.0)[:, None].astype(d_s.dtype)
        self.memory(state).shape_lines = e_s.astype(np.complex64)
        step = record_from_lines(d_s, n)
        step *= ctx.taper[:, None]
        first.direction += step

    def learn(self, pair: Pair, ctx: CampaignContext, state: CampaignState) -> None:
        mem = self.memory(state)
        if pair.planned and mem.shape_lines is not None:
            pair.notes["shape_lines"] = mem.shape_lines
        mem.shape_lines = None                               # the first pair's only
