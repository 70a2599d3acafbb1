"""The rigs' integrators: the C kernels (built at first use) or their pure-Python twins.

* ``suspension_kernel.c``: the corner kernel, shipped as package data; its ``#define`` lines are
  the parameter layout;
* ``vehicle_kernel.c``: the full-vehicle kernel (four corners of the corner kernel's functions
  coupled through the body); it includes ``suspension_kernel.c``;
* :mod:`.layout`: those layouts parsed from the C files (``PIDX``, ``NPAR``, ``NSTATE``,
  ``VEHICLE_LAYOUT``, ...);
* :mod:`.build`: compiles, caches (``~/.cache/rig_sim``, keyed by the sources' hash) and loads them;
* :mod:`.twin`, :mod:`.vehicle_twin`: the line-by-line pure-Python transcriptions.

:func:`simulate` and :func:`simulate_vehicle` run whichever is available (or the one asked
for); the state vectors they take and return are complete, so a playout simulated block by
block equals one call.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .build import (kernel_error, kernel_library, load_kernel, load_vehicle_kernel, run_c, vehicle_kernel_error,
                    vehicle_kernel_library)
from .layout import LAYOUT, NI, NOUT, NPAR, NSTATE, PIDX, VEHICLE_LAYOUT
from .twin import run_python
from .vehicle_twin import run_vehicle_python

__all__ = ["simulate", "simulate_vehicle", "kernel_backend", "vehicle_kernel_backend", "LAYOUT", "VEHICLE_LAYOUT",
           "PIDX", "NPAR", "NSTATE", "NI", "NOUT"]

_VEHICLE_SIZES = (3 * VEHICLE_LAYOUT.ncorner, VEHICLE_LAYOUT.npar, VEHICLE_LAYOUT.nstate, VEHICLE_LAYOUT.nout)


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


def simulate_vehicle(cmd: np.ndarray, pvec: np.ndarray, state: np.ndarray,
                     backend: Optional[str] = None) -> tuple[np.ndarray, int]:
    """Simulate full-vehicle controller steps from ``state`` (updated in place).

    Parameters
    ----------
    cmd : ndarray
        Commands, steps x 12 (per corner FL FR RL RR: N, N, m; vehicle axes).
    pvec : ndarray
        The flat parameter vector (:func:`rig_sim.core.vehicle_params.vehicle_param_vector`).
    state : ndarray
        The state vector (float64, contiguous), updated in place.
    backend : {None, "c", "python"}
        As for :func:`simulate`.

    Returns
    -------
    out : ndarray
        steps x VEHICLE_LAYOUT.nout: per corner spindle forces (N, preload removed, vehicle
        axes) and piston displacements (m), then body heave (m), roll and pitch (rad).
    rc : int
        0, or 1 + the step at which the state became non-finite.
    """
    if backend not in (None, "c", "python"):
        raise ValueError(f"backend must be None, 'c' or 'python', got {backend!r}")
    fn = load_vehicle_kernel() if backend in (None, "c") else None
    if backend == "c" and fn is None:
        raise RuntimeError(f"C kernel unavailable: {vehicle_kernel_error()}")
    if fn is not None:
        return run_c(fn, cmd, pvec, state, _VEHICLE_SIZES)
    return run_vehicle_python(cmd, pvec, state)


def vehicle_kernel_backend() -> str:
    """Which integrator :func:`simulate_vehicle` uses by default.

    Returns
    -------
    str
        ``"c"`` or ``"python (<why the C kernel is not loaded>)"``.
    """
    return "c" if load_vehicle_kernel() is not None else f"python ({vehicle_kernel_error()})"


__all__ += ["kernel_error", "kernel_library", "load_kernel", "load_vehicle_kernel", "vehicle_kernel_error",
            "vehicle_kernel_library"]
