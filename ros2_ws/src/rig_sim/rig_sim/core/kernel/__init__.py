"""The suspension rig's integrator: the C kernel (built at first use) or its pure-Python twin.

* ``suspension_kernel.c``: the kernel, shipped as package data; its ``#define`` lines are the
  parameter layout;
* :mod:`.layout`: that layout parsed from the C file (``PIDX``, ``NPAR``, ``NSTATE``, ...);
* :mod:`.build`: compiles, caches (``~/.cache/rig_sim``, keyed by the source hash) and loads it;
* :mod:`.twin`: the line-by-line pure-Python transcription.

:func:`simulate` runs whichever is available (or the one asked for); the state vector it
takes and returns is complete, so a playout simulated block by block equals one call.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .build import kernel_error, kernel_library, load_kernel, run_c
from .layout import LAYOUT, NI, NOUT, NPAR, NSTATE, PIDX
from .twin import run_python

__all__ = ["simulate", "kernel_backend", "LAYOUT", "PIDX", "NPAR", "NSTATE", "NI", "NOUT"]


def simulate(cmd: np.ndarray, pvec: np.ndarray, state: np.ndarray,
             backend: Optional[str] = None) -> tuple[np.ndarray, int]:
    """Simulate controller steps from ``state`` (updated in place).

    Parameters
    ----------
    cmd : ndarray
        Commands, steps x 3 (N, N, m).
    pvec : ndarray
        The flat parameter vector (:func:`rig_sim.core.params.param_vector`).
    state : ndarray
        The state vector (float64, contiguous), updated in place.
    backend : {None, "c", "python"}
        None: the C kernel when it loads, else the twin; "c": the C kernel or RuntimeError;
        "python": the twin.

    Returns
    -------
    out : ndarray
        steps x NOUT: spindle forces (N, preload removed), piston displacements (m).
    rc : int
        0, or 1 + the step at which the state became non-finite.
    """
    if backend not in (None, "c", "python"):
        raise ValueError(f"backend must be None, 'c' or 'python', got {backend!r}")
    fn = load_kernel() if backend in (None, "c") else None
    if backend == "c" and fn is None:
        raise RuntimeError(f"C kernel unavailable: {kernel_error()}")
    if fn is not None:
        return run_c(fn, cmd, pvec, state)
    return run_python(cmd, pvec, state)


def kernel_backend() -> str:
    """Which integrator :func:`simulate` uses by default.

    Returns
    -------
    str
        ``"c"`` or ``"python (<why the C kernel is not loaded>)"``.
    """
    return "c" if load_kernel() is not None else f"python ({kernel_error()})"


__all__ += ["kernel_error", "kernel_library", "load_kernel"]
