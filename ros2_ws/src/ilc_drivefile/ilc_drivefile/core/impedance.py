"""The impedance Z(f) on a record's FFT lines, stored only where it is non-zero.

The campaign applies Z to whole records (d = Z e, eqs 13-14) and updates it with Broyden's
method (eq 19). Z is zero above the control band, so only the record's first lines (up to
the band's upper edge) are stored: for 24 channels x 30 min at 512 Hz that is
about 91 000 of 461 313 lines. Shapes: ``lines`` is (L, N, M), mapping M response channels
to N drive channels on the record lines ``numpy.fft.rfftfreq(num_samples, 1/fs)[:L]``.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .frf import FrfEstimate, impedance, interpolate_lines
from .ilc import BandScale, active_lines, apply_lines, apply_to_spectrum, broyden_lines
from .spectra import inband_spectrum


class Impedance:
    """Z(f) on the first ``lines.shape[0]`` FFT lines of a record of ``num_samples`` samples."""

    def __init__(self, lines: np.ndarray, num_samples: int) -> None:
        lines = np.asarray(lines)
        if lines.ndim != 3 or not np.iscomplexobj(lines):
            raise ValueError(f"impedance lines must be complex (L, N, M), got {lines.dtype} {lines.shape}")
        total = int(num_samples) // 2 + 1
        if lines.shape[0] > total:
            raise ValueError(f"{lines.shape[0]} lines for a record of {num_samples} samples ({total} lines)")
        self.num_samples = int(num_samples)
        self.lines = lines

    @property
    def lines(self) -> np.ndarray:
        """Z on the stored lines, (L, N, M)."""
        return self._lines

    @lines.setter
    def lines(self, value: np.ndarray) -> None:
        self._lines = value
        self._active: Optional[np.ndarray] = None

    @property
    def active(self) -> np.ndarray:
        """The lines where Z is not zero (computed once per ``lines``: eq 19 never updates a zero
        line, and turns a non-zero one to zero only by an exact cancellation)."""
        if self._active is None:
            self._active = active_lines(self._lines)
        return self._active

    @property
    def num_drives(self) -> int:
        return int(self.lines.shape[1])

    @property
    def num_responses(self) -> int:
        return int(self.lines.shape[2])

    @property
    def nbytes(self) -> int:
        return int(self.lines.nbytes)

    def apply(self, x: np.ndarray, band_scale: Optional[BandScale] = None) -> np.ndarray:
        """Z x for a record ``x`` (num_samples x M): the search direction of eqs 13-14
        (``band_scale``: x's spectrum scaled per band and channel first, :func:`~.ilc.apply_lines`)."""
        if x.shape[0] != self.num_samples:
            raise ValueError(f"record of {x.shape[0]} samples for an impedance of {self.num_samples}")
        return apply_lines(self.lines, x, band_scale)

    def apply_spectrum(self, spectrum: np.ndarray, band_scale: Optional[BandScale] = None) -> np.ndarray:
        """Z x for a record given by its spectrum on (at least) the stored lines (lines x M)."""
        return apply_to_spectrum(self.lines, spectrum, self.num_samples, band_scale)

    def broyden_update(self, drive_step: np.ndarray, response_step: np.ndarray, *,
                       min_relative_energy: float = 1e-4, min_cosine: float = 1e-3,
                       max_relative_correction: float = np.inf,
                       response_lines: Optional[np.ndarray] = None) -> np.ndarray:
        """Eq 19 in place with s = FFT(drive_step), dy = FFT(response_step); returns the updated lines' mask.

        ``response_lines``: dy's spectrum on the stored lines when the caller has it already.
        See :func:`ilc_drivefile.core.ilc.broyden_lines` for the lines skipped.
        """
        n, dt = self.lines.shape[0], self.lines.dtype.type
        s = inband_spectrum(drive_step, n, dt)
        dy = (inband_spectrum(response_step, n, dt) if response_lines is None
              else np.asarray(response_lines)[:n].astype(dt, copy=False))
        return broyden_lines(self.lines, s, dy, min_relative_energy=min_relative_energy, min_cosine=min_cosine,
                             max_relative_correction=max_relative_correction, active=self.active)

    def copy(self) -> "Impedance":
        return Impedance(self.lines.copy(), self.num_samples)

    def full_lines(self) -> np.ndarray:
        """Z on every line of the record (zeros above the stored ones); for tests and plots."""
        out = np.zeros((self.num_samples // 2 + 1,) + self.lines.shape[1:], dtype=self.lines.dtype)
        out[:self.lines.shape[0]] = self.lines
        return out


def record_impedance(estimate: FrfEstimate, *, band: tuple[float, float], sample_rate: float,
                     num_samples: int, rcond: float = 1e-3, dtype: type = np.complex128) -> Impedance:
    """Z = G^+ (eq 2, scaled truncated SVD) from an FRF estimate, on a record's FFT lines.

    Parameters
    ----------
    estimate : FrfEstimate
        The identified FRF (H1) on its own lines.
    band : (float, float)
        Control band, Hz: Z is zero above it and held quasi-static below (see
        :func:`ilc_drivefile.core.frf.impedance`).
    sample_rate : float
        Hz.
    num_samples : int
        Length of the records Z will be applied to.
    rcond : float
        SVD truncation relative to the largest singular value of each line.
    dtype : numpy complex type
        complex128 (default) or complex64 (half the memory).

    Returns
    -------
    Impedance
        Z linearly interpolated from the FRF lines onto the record's lines up to the band's
        upper edge (every line above it is zero).
    """
    z = impedance(estimate.frf, estimate.freqs, band=band, drive_scale=estimate.drive_rms,
                  response_scale=estimate.response_rms, rcond=rcond)
    record_freqs = np.fft.rfftfreq(int(num_samples), 1.0 / float(sample_rate))
    stored = int(np.searchsorted(record_freqs, float(band[1]), side="right"))      # Z = 0 above the band
    return Impedance(interpolate_lines(estimate.freqs, z, record_freqs[:stored], dtype=dtype), num_samples)
