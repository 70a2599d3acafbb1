"""The FRF file: an identification saved so a later campaign can reuse it (``frf_from:=``).

Format (``.npz``, numpy's zip of ``.npy`` arrays, read with ``allow_pickle=False``):

============== ============ ==========================================================
array          dtype        meaning
============== ============ ==========================================================
format         str          ``ilc_drivefile.frf/1``
freqs          float64 (F,) Hz
frf            complex (F, M, N)   G[f, m, a]: drive a -> response m (H1)
coherence      float64 (F, M)      multiple coherence of each response
drive_rms      float64 (N,) RMS of the identification drive per drive channel
response_rms   float64 (M,) RMS of the identification response
averages       int64 ()     Welch averages
sample_rate    float64 ()   Hz of the identification records
drive_channels str (N,)     drive channel names, in the frf's order
response_channels str (M,)  response channel names
============== ============ ==========================================================

Every run directory holds one (``frf.npz``) once its identification is done; a lab may
write its own in this format from another tool.
"""
from __future__ import annotations

import io
import os
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .atomic import atomic_write_bytes
from .frf import FrfEstimate
from .records import InputError, check_regular_file

FRF_FORMAT = "ilc_drivefile.frf/1"


@dataclass(frozen=True)
class FrfFile:
    """An FRF estimate with what it was measured on."""

    estimate: FrfEstimate
    sample_rate: float
    drive_channels: tuple[str, ...]
    response_channels: tuple[str, ...]


def encode_frf(f: FrfFile) -> bytes:
    """The ``.npz`` bytes of an FRF file."""
    est = f.estimate
    buf = io.BytesIO()
    np.savez(buf, format=np.array(FRF_FORMAT), freqs=est.freqs, frf=est.frf, coherence=est.coherence,
             drive_rms=est.drive_rms, response_rms=est.response_rms, averages=np.array(int(est.averages)),
             sample_rate=np.array(float(f.sample_rate)), drive_channels=np.array(list(f.drive_channels), dtype=str),
             response_channels=np.array(list(f.response_channels), dtype=str))
    return buf.getvalue()


def write_frf(path: str | os.PathLike[str], f: FrfFile) -> None:
    """Write an FRF file atomically."""
    atomic_write_bytes(path, encode_frf(f))


def read_frf(path: str | os.PathLike[str]) -> FrfFile:
    """Read an FRF file; InputError (one line naming the file and the field) if it is not one."""
    source = os.fspath(path)
    check_regular_file(source)
    try:
        with np.load(source, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # zip or npy format errors of any kind
        raise InputError(source, "file", f"not an FRF file (.npz): {type(exc).__name__}") from None
    if str(arrays.get("format", "")) != FRF_FORMAT:
        raise InputError(source, "format", f"expected {FRF_FORMAT!r}")
    try:
        frf = np.asarray(arrays["frf"])
        freqs = np.asarray(arrays["freqs"], dtype=np.float64)
        f_count, m, n = frf.shape
        est = FrfEstimate(freqs=freqs, frf=frf.astype(np.complex128),
                          coherence=np.asarray(arrays["coherence"], dtype=np.float64).reshape(f_count, m),
                          drive_rms=np.asarray(arrays["drive_rms"], dtype=np.float64).reshape(n),
                          response_rms=np.asarray(arrays["response_rms"], dtype=np.float64).reshape(m),
                          averages=int(arrays["averages"]))
        out = FrfFile(est, float(arrays["sample_rate"]), tuple(str(c) for c in arrays["drive_channels"]),
                      tuple(str(c) for c in arrays["response_channels"]))
    except KeyError as exc:
        raise InputError(source, str(exc.args[0]), "missing array") from None
    except (ValueError, TypeError) as exc:
        raise InputError(source, "frf", f"inconsistent shapes: {exc}") from None
    _check(source, out)
    return out


def _check(source: str, f: FrfFile) -> None:
    est = f.estimate
    if est.freqs.ndim != 1 or est.freqs.size != est.frf.shape[0] or np.any(np.diff(est.freqs) <= 0):
        raise InputError(source, "freqs", "must be increasing, one per FRF line")
    if not (np.all(np.isfinite(est.frf)) and np.all(np.isfinite(est.drive_rms))):
        raise InputError(source, "frf", "contains NaN or Inf")
    if len(f.drive_channels) != est.frf.shape[2] or len(f.response_channels) != est.frf.shape[1]:
        raise InputError(source, "channels", f"{len(f.response_channels)} x {len(f.drive_channels)} names for an "
                         f"FRF of {est.frf.shape[1]} x {est.frf.shape[2]}")
    if not (np.isfinite(f.sample_rate) and f.sample_rate > 0):
        raise InputError(source, "sample_rate", f"must be positive, got {f.sample_rate!r}")


def check_frf_against_rig(f: FrfFile, source: str, drive_channels: Sequence[str], response_channels: Sequence[str],
                          sample_rate: float) -> None:
    """InputError unless the FRF was measured on these channels at this sample rate."""
    if abs(f.sample_rate - sample_rate) > 1e-6 * sample_rate:
        raise InputError(source, "sample_rate", f"FRF measured at {f.sample_rate:g} Hz, the rig runs at "
                         f"{float(sample_rate):g} Hz")
    if list(f.drive_channels) != list(drive_channels) or list(f.response_channels) != list(response_channels):
        raise InputError(source, "channels", f"FRF of drives {list(f.drive_channels)} -> responses "
                         f"{list(f.response_channels)}, the rig has {list(drive_channels)} -> {list(response_channels)}")
