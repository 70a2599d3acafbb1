"""Builds the C kernel with the system compiler, caches the library and loads it with ctypes.

The library is compiled at first use (``cc -O2 -fPIC -shared``) into ``$RIG_SIM_CACHE`` or
``$XDG_CACHE_HOME/rig_sim`` or ``~/.cache/rig_sim``, named by the hash of the source (so a
changed source is rebuilt, and concurrent first uses are safe: the library is renamed into
place atomically).  ``RIG_SIM_PURE_PYTHON=1`` (or no compiler) leaves the C kernel unloaded;
the callers then use the pure-Python twin.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import warnings
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .layout import LAYOUT, kernel_source

KernelFunction = Callable[..., int]

_LOCK = threading.Lock()
_KERNEL: Optional[KernelFunction] = None
_TRIED = False
_ERROR = ""
_LIBRARY = ""


def cache_dir() -> Path:
    """The directory compiled kernels are cached in.

    Returns
    -------
    Path
        ``$RIG_SIM_CACHE``, else ``$XDG_CACHE_HOME/rig_sim``, else ``~/.cache/rig_sim``.
    """
    if os.environ.get("RIG_SIM_CACHE"):
        return Path(os.environ["RIG_SIM_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rig_sim"


def library_path(source: str) -> Path:
    """The cached library's path for a kernel source (keyed by the hash of source and platform).

    Parameters
    ----------
    source : str
        The C source.

    Returns
    -------
    Path
        ``<cache_dir>/suspension_<hash>.so``.
    """
    tag = hashlib.sha1((source + sys.platform).encode()).hexdigest()[:16]
    return cache_dir() / f"suspension_{tag}.so"


def _compile(source: str, lib: Path) -> None:
    """Compile ``source`` into ``lib`` (atomically renamed into place)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise RuntimeError("no C compiler (cc, gcc, clang) on PATH")
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        c_file = Path(tmp) / "suspension_kernel.c"
        c_file.write_text(source, encoding="utf-8")
        so_tmp = Path(tmp) / "suspension.so"
        res = subprocess.run([cc, "-O2", "-fPIC", "-shared", "-o", str(so_tmp), str(c_file), "-lm"],
                             capture_output=True, text=True, timeout=120)
        if res.returncode != 0:
            raise RuntimeError(f"{cc} failed: {res.stderr.strip()[:400]}")
        os.replace(so_tmp, lib)


def _load(lib: Path) -> KernelFunction:
    """Load the library, check its layout against the parsed one, return ``rig_simulate``."""
    dll = ctypes.CDLL(str(lib))
    sizes = (ctypes.c_int * 4)()
    dll.rig_kernel_sizes(sizes)
    want = (LAYOUT.npar, LAYOUT.nstate, LAYOUT.ni, LAYOUT.nout)
    if tuple(sizes) != want:
        raise RuntimeError(f"{lib} has sizes {tuple(sizes)}, the source {want}")
    fn = dll.rig_simulate
    dptr = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.c_int, dptr, dptr, dptr, dptr]
    fn.restype = ctypes.c_int
    return fn


def load_kernel() -> Optional[KernelFunction]:
    """Compile (once, cached) and load the C kernel.

    Returns
    -------
    callable or None
        The ctypes function ``rig_simulate(n, cmd, p, state, out)``, or None when it is
        unavailable (``RIG_SIM_PURE_PYTHON`` set, no compiler, build failure; see
        :func:`kernel_error`).  The first failure warns once (RuntimeWarning).
    """
    global _KERNEL, _TRIED, _ERROR, _LIBRARY
    with _LOCK:
        if _TRIED:
            return _KERNEL
        _TRIED = True
        if os.environ.get("RIG_SIM_PURE_PYTHON", "") not in ("", "0"):
            _ERROR = "RIG_SIM_PURE_PYTHON is set"
            return None
        try:
            source = kernel_source()
            lib = library_path(source)
            if not lib.exists():
                _compile(source, lib)
            _KERNEL, _LIBRARY = _load(lib), str(lib)
        except Exception as exc:  # depends on the machine: no compiler, read-only cache ...
            _ERROR = f"{type(exc).__name__}: {exc}"
            warnings.warn(f"rig_sim: C kernel unavailable ({_ERROR}); using the pure-Python twin "
                          "(same results, about 45x slower)", RuntimeWarning, stacklevel=2)
        return _KERNEL


def kernel_error() -> str:
    """Why the C kernel is not loaded ("" when it is, or before the first attempt).

    Returns
    -------
    str
        One line.
    """
    return _ERROR


def kernel_library() -> str:
    """The path of the loaded kernel library ("" when none is loaded).

    Returns
    -------
    str
        A path in :func:`cache_dir`.
    """
    return _LIBRARY


def run_c(fn: KernelFunction, cmd: np.ndarray, pvec: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, int]:
    """Simulate ``cmd.shape[0]`` controller steps with the C kernel.

    Parameters
    ----------
    fn : callable
        The loaded kernel (:func:`load_kernel`).
    cmd : ndarray
        Commands, steps x 3 (N, N, m).
    pvec : ndarray
        The flat parameter vector (float64, contiguous).
    state : ndarray
        The state vector (float64, contiguous), updated in place.

    Returns
    -------
    out : ndarray
        steps x NOUT: spindle forces (N, preload removed), piston displacements (m).
    rc : int
        0, or 1 + the step at which the state became non-finite.
    """
    cmd = np.ascontiguousarray(cmd, dtype=np.float64)
    if pvec.shape != (LAYOUT.npar,) or state.shape != (LAYOUT.nstate,):
        raise ValueError(f"parameter vector {pvec.shape} / state {state.shape} do not fit the kernel layout")
    if not (pvec.flags.c_contiguous and state.flags.c_contiguous and state.dtype == np.float64):
        raise ValueError("parameter and state vectors must be contiguous float64")
    out = np.zeros((cmd.shape[0], LAYOUT.nout))
    dptr = ctypes.POINTER(ctypes.c_double)
    rc = fn(int(cmd.shape[0]), cmd.ctypes.data_as(dptr), pvec.ctypes.data_as(dptr),
            state.ctypes.data_as(dptr), out.ctypes.data_as(dptr))
    return out, int(rc)
