"""Builds the C kernels with the system compiler, caches the libraries and loads them with ctypes.

Two kernels: the corner (``suspension_kernel.c``) and the full vehicle (``vehicle_kernel.c``,
which includes the corner's source).  Each library is compiled at first use
(``cc -O3 -fno-math-errno -ffp-contract=off -fPIC -shared``) into ``$RIG_SIM_CACHE`` or ``$XDG_CACHE_HOME/rig_sim`` or
``~/.cache/rig_sim``, named by the hash of its sources (so a changed source is rebuilt, and
concurrent first uses are safe: the library is renamed into place atomically).
``RIG_SIM_PURE_PYTHON=1`` (or no compiler) leaves the C kernels unloaded; the callers then use
the pure-Python twins.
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .layout import LAYOUT, SOURCE_NAME, VEHICLE_LAYOUT, VEHICLE_SOURCE_NAME, kernel_source

KernelFunction = Callable[..., int]

#: compiler flags: optimised, position independent; -fno-math-errno drops the errno branch around
#: sqrt (results unchanged), -ffp-contract=off keeps a*b+c unfused on FMA machines, so the C kernel
#: computes exactly the twin's IEEE operations (no -ffast-math: no reassociation either)
CFLAGS = ("-O3", "-fno-math-errno", "-ffp-contract=off", "-fPIC", "-shared")

_LOCK = threading.Lock()


@dataclass
class _Kernel:
    """One C kernel: its sources (the first is compiled), entry points, sizes and load state."""

    stem: str                      # library file name prefix
    sources: tuple[str, ...]       # package files written next to each other, the first compiled
    function: str                  # the simulate entry point
    sizes_function: str
    sizes: tuple[int, ...]         # what the sizes function must report
    fn: Optional[KernelFunction] = None
    tried: bool = False
    error: str = ""
    library: str = ""
    texts: dict[str, str] = field(default_factory=dict)


_CORNER = _Kernel("suspension", (SOURCE_NAME,), "rig_simulate", "rig_kernel_sizes",
                  (LAYOUT.npar, LAYOUT.nstate, LAYOUT.ni, LAYOUT.nout))
_VEHICLE = _Kernel("vehicle", (VEHICLE_SOURCE_NAME, SOURCE_NAME), "vehicle_simulate", "vehicle_kernel_sizes",
                   (VEHICLE_LAYOUT.npar, VEHICLE_LAYOUT.nstate, VEHICLE_LAYOUT.nout, VEHICLE_LAYOUT.nbody,
                    LAYOUT.npar, LAYOUT.nstate))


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


def library_path(source: str, stem: str = "suspension") -> Path:
    """The cached library's path for a kernel source (keyed by the hash of source and platform).

    Parameters
    ----------
    source : str
        The C source (for the vehicle kernel: its sources concatenated).
    stem : str
        The library's name prefix (``suspension`` or ``vehicle``).

    Returns
    -------
    Path
        ``<cache_dir>/<stem>_<hash>.so``.
    """
    tag = hashlib.sha1((source + sys.platform + " ".join(CFLAGS)).encode()).hexdigest()[:16]
    return cache_dir() / f"{stem}_{tag}.so"


def _compile(texts: dict[str, str], main: str, lib: Path) -> None:
    """Compile ``texts[main]`` (the other files next to it) into ``lib`` (atomically renamed into place)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise RuntimeError("no C compiler (cc, gcc, clang) on PATH")
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        for name, text in texts.items():
            (Path(tmp) / name).write_text(text, encoding="utf-8")
        so_tmp = Path(tmp) / "kernel.so"
        res = subprocess.run([cc, *CFLAGS, "-o", str(so_tmp), str(Path(tmp) / main), "-lm"],
                             capture_output=True, text=True, timeout=120)
        if res.returncode != 0:
            raise RuntimeError(f"{cc} failed: {res.stderr.strip()[:400]}")
        os.replace(so_tmp, lib)


def _load(k: _Kernel, lib: Path) -> KernelFunction:
    """Load the library, check its layout against the parsed one, return the simulate function."""
    dll = ctypes.CDLL(str(lib))
    sizes = (ctypes.c_int * len(k.sizes))()
    getattr(dll, k.sizes_function)(sizes)
    if tuple(sizes) != k.sizes:
        raise RuntimeError(f"{lib} has sizes {tuple(sizes)}, the source {k.sizes}")
    fn = getattr(dll, k.function)
    dptr = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.c_int, dptr, dptr, dptr, dptr]
    fn.restype = ctypes.c_int
    return fn


def _load_kernel(k: _Kernel) -> Optional[KernelFunction]:
    """Compile (once, cached) and load kernel ``k``; None when unavailable (warns once)."""
    with _LOCK:
        if k.tried:
            return k.fn
        k.tried = True
        if os.environ.get("RIG_SIM_PURE_PYTHON", "") not in ("", "0"):
            k.error = "RIG_SIM_PURE_PYTHON is set"
            return None
        try:
            texts = {name: kernel_source(name) for name in k.sources}
            lib = library_path("".join(texts[name] for name in k.sources), k.stem)
            if not lib.exists():
                _compile(texts, k.sources[0], lib)
            k.fn, k.library = _load(k, lib), str(lib)
        except Exception as exc:  # depends on the machine: no compiler, read-only cache ...
            k.error = f"{type(exc).__name__}: {exc}"
            warnings.warn(f"rig_sim: C kernel unavailable ({k.sources[0]}: {k.error}); using the pure-Python "
                          "twin (same results, about 45x slower)", RuntimeWarning, stacklevel=3)
        return k.fn


def load_kernel() -> Optional[KernelFunction]:
    """Compile (once, cached) and load the corner's C kernel.

    Returns
    -------
    callable or None
        The ctypes function ``rig_simulate(n, cmd, p, state, out)``, or None when it is
        unavailable (``RIG_SIM_PURE_PYTHON`` set, no compiler, build failure; see
        :func:`kernel_error`).  The first failure warns once (RuntimeWarning).
    """
    return _load_kernel(_CORNER)


def load_vehicle_kernel() -> Optional[KernelFunction]:
    """Compile (once, cached) and load the full-vehicle C kernel.

    Returns
    -------
    callable or None
        The ctypes function ``vehicle_simulate(n, cmd, p, state, out)``, or None when it is
        unavailable (see :func:`vehicle_kernel_error`).
    """
    return _load_kernel(_VEHICLE)


def kernel_error() -> str:
    """Why the corner's C kernel is not loaded ("" when it is, or before the first attempt).

    Returns
    -------
    str
        One line.
    """
    return _CORNER.error


def vehicle_kernel_error() -> str:
    """Why the full-vehicle C kernel is not loaded ("" when it is, or before the first attempt).

    Returns
    -------
    str
        One line.
    """
    return _VEHICLE.error


def kernel_library() -> str:
    """The path of the loaded corner kernel library ("" when none is loaded).

    Returns
    -------
    str
        A path in :func:`cache_dir`.
    """
    return _CORNER.library


def vehicle_kernel_library() -> str:
    """The path of the loaded full-vehicle kernel library ("" when none is loaded).

    Returns
    -------
    str
        A path in :func:`cache_dir`.
    """
    return _VEHICLE.library


def run_c(fn: KernelFunction, cmd: np.ndarray, pvec: np.ndarray, state: np.ndarray,
          sizes: tuple[int, int, int, int] = (3, LAYOUT.npar, LAYOUT.nstate, LAYOUT.nout)) -> tuple[np.ndarray, int]:
    """Simulate ``cmd.shape[0]`` controller steps with a C kernel.

    Parameters
    ----------
    fn : callable
        The loaded kernel (:func:`load_kernel` or :func:`load_vehicle_kernel`).
    cmd : ndarray
        Commands, steps x channels (N, N, m per corner).
    pvec : ndarray
        The flat parameter vector (float64, contiguous).
    state : ndarray
        The state vector (float64, contiguous), updated in place.
    sizes : tuple of int
        Command channels, parameter, state and output lengths (default: the corner's).

    Returns
    -------
    out : ndarray
        steps x outputs: spindle forces (N, preload removed), piston displacements (m), ...
    rc : int
        0, or 1 + the step at which the state became non-finite.
    """
    nch, npar, nstate, nout = sizes
    cmd = np.ascontiguousarray(cmd, dtype=np.float64)
    if cmd.ndim != 2 or cmd.shape[1] != nch:
        raise ValueError(f"commands {cmd.shape} do not fit the kernel's {nch} channels")
    if pvec.shape != (npar,) or state.shape != (nstate,):
        raise ValueError(f"parameter vector {pvec.shape} / state {state.shape} do not fit the kernel layout")
    if not (pvec.flags.c_contiguous and state.flags.c_contiguous and state.dtype == np.float64):
        raise ValueError("parameter and state vectors must be contiguous float64")
    out = np.zeros((cmd.shape[0], nout))
    dptr = ctypes.POINTER(ctypes.c_double)
    rc = fn(int(cmd.shape[0]), cmd.ctypes.data_as(dptr), pvec.ctypes.data_as(dptr),
            state.ctypes.data_as(dptr), out.ctypes.data_as(dptr))
    return out, int(rc)
