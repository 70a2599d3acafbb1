"""The campaign timeline: where each playout and iteration sits on the record's time axis.

Messages are not placed at wall-clock time but so that Foxglove's Plot panel (x axis =
time) draws each playout in a window of its own, and the plots of one iteration line up:

* identification playouts occupy ``[0, T_id + gap)`` one after another;
* iteration ``k`` (k = 0 is the initial drive) occupies ``[t_iter + k W, t_iter + (k+1) W)``
  with ``W = ceil(T_rec + gap)`` seconds (``T_rec`` the played record, target plus lead-in and
  lead-out) and ``t_iter`` the end of the identification windows; its estimating and
  rejected playouts share that window, on their own topics;
* sample ``i`` of a playout starting at ``t0`` is stamped ``t0 + i / fs``.

Times are seconds from the record's start ``t_start_ns`` (a wall-clock second, so Foxglove
shows a real date). Pure: no I/O, no clock.
"""
from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np


class Timeline:
    """Assigns playout windows in the order playouts start."""

    def __init__(self, t_start_ns: int, sample_rate: float, target_samples: int, gap_s: float = 2.0) -> None:
        self.t_start_ns = int(t_start_ns)
        self.fs = float(sample_rate)
        self.target_samples = int(target_samples)
        self.gap_s = float(gap_s)
        self.identification_end_s = 0.0
        self.iteration_origin_s: Optional[float] = None
        self.window_s: Optional[float] = None
        self.record_samples: Optional[int] = None

    def place(self, purpose: str, iteration: int, n_samples: int) -> tuple[float, bool]:
        """Start (s) of a playout's window, and whether this playout fixed the iteration windows."""
        if purpose == "identification":
            t0 = self.identification_end_s
            self.identification_end_s = t0 + math.ceil(n_samples / self.fs + self.gap_s)
            return t0, False
        fixed = False
        if self.iteration_origin_s is None:
            self.iteration_origin_s = self.identification_end_s
            self.record_samples = int(n_samples)
            self.window_s = float(math.ceil(n_samples / self.fs + self.gap_s))
            fixed = True
        return self.window_start_s(max(int(iteration), 0)), fixed

    def window_start_s(self, iteration: int) -> Optional[float]:
        """Start (s) of iteration k's window, once the first iteration playout fixed them."""
        if self.iteration_origin_s is None or self.window_s is None:
            return None
        return self.iteration_origin_s + int(iteration) * self.window_s

    def lead_samples(self, n_samples: int) -> int:
        """Lead-in of a played record of ``n_samples`` around the target section."""
        return max(0, (int(n_samples) - self.target_samples) // 2)

    def ns(self, t_s: float) -> int:
        """Campaign seconds -> absolute nanoseconds (MCAP log time and header stamp)."""
        return self.t_start_ns + int(round(t_s * 1e9))

    def sample_ns(self, t0_s: float, positions: np.ndarray) -> np.ndarray:
        """Stamps of (possibly fractional) sample positions of a playout starting at ``t0_s``."""
        return self.ns(t0_s) + np.round(np.asarray(positions, dtype=np.float64) * (1e9 / self.fs)).astype(np.int64)

    def describe(self) -> dict[str, Any]:
        """The numbers of the ``timeline`` event."""
        n = self.record_samples
        return {"t_start_ns": self.t_start_ns, "iteration_origin_s": self.iteration_origin_s,
                "window_s": self.window_s, "record_samples": n, "gap_s": self.gap_s,
                "lead_samples": None if n is None else self.lead_samples(n), "sample_rate": self.fs}
