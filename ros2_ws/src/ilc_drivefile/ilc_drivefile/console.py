"""What ``iterate`` prints on stdout: one line per iteration, and the identification's figures."""
from __future__ import annotations

from typing import Callable, Optional, TextIO

import numpy as np

from .core.campaign import IterationRecord, Observer, Playout
from .core.frf import FrfEstimate


class ConsoleObserver(Observer):
    """One line per iteration with every channel's relative RMS error (eq 39)."""

    def __init__(self, channel_names: list[str], band: tuple[float, float], out: TextIO,
                 record: Optional[Callable[[str], None]] = None) -> None:
        """``record``: also called with every line printed (the run's log: the ROS log file, /rosout)."""
        self.names = channel_names
        self.band = band
        self.out = out
        self.record = record

    def _print(self, text: str) -> None:
        print(text, file=self.out, flush=True)
        if self.record is not None:
            self.record(text)

    def playout_done(self, playout: Playout) -> None:
        if playout.purpose == "identification":
            self._print(f"identification: played {playout.drive.shape[0]} samples of white-pink noise "
                        f"in {playout.seconds:.1f} s")

    def identification_done(self, estimate: FrfEstimate) -> None:
        inband = (estimate.freqs >= self.band[0]) & (estimate.freqs <= self.band[1])
        coh = estimate.coherence[inband]
        self._print(f"identification: H1 FRF {estimate.frf.shape[1]}x{estimate.frf.shape[2]}, "
                    f"{estimate.averages} averages, coherence in band min {coh.min():.3f} mean {coh.mean():.3f}")

    def iteration_done(self, record: IterationRecord, converged: bool) -> None:
        errs = "  ".join(f"{n} {v:7.2f}" for n, v in zip(self.names, record.rms_error_pct))
        gain = "   -  " if not np.isfinite(record.gain) else f"{record.gain:6.3f}"
        self._print(f"k={record.iteration:3d}  gain {gain}  rms error %  {errs}   playouts {record.playouts_total}"
                    + ("  converged" if converged else ""))
