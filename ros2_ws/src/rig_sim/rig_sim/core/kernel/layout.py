"""The suspension kernel's parameter and state layout, parsed from ``suspension_kernel.c``.

The C file is the one place the layout is written: ``#define NAME p[i]`` (a scalar) and
``#define NAME(i) p[i0 + (i)]`` (a per-axis vector of three), plus the sizes ``RIG_NPAR``,
``RIG_NSTATE``, ``RIG_NI`` and ``RIG_NOUT``.  :func:`parse_layout` reads them, and the module
constants below are the layout of the shipped file, so the Python twin and
:func:`rig_sim.core.params.param_vector` index the vector exactly as the C code does.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources

#: file name of the kernel source inside this package
SOURCE_NAME = "suspension_kernel.c"

_SCALAR = re.compile(r"^#define\s+([A-Z][A-Z0-9_]*)\s+p\[(\d+)\]", re.MULTILINE)
_VECTOR = re.compile(r"^#define\s+([A-Z][A-Z0-9_]*)\(i\)\s+p\[(\d+)\s*\+\s*\(i\)\]", re.MULTILINE)
_SIZE = re.compile(r"^#define\s+RIG_(NPAR|NSTATE|NI|NOUT)\s+(\d+)", re.MULTILINE)


@dataclass(frozen=True)
class KernelLayout:
    """Where each named parameter sits in the flat vector, and the kernel's sizes."""

    scalars: dict[str, int]   #: scalar name -> index
    vectors: dict[str, int]   #: vector name -> index of its x component (y, z follow)
    npar: int                 #: length of the parameter vector
    nstate: int               #: length of the state vector
    ni: int                   #: leading states integrated by RK4
    nout: int                 #: outputs per controller step

    @property
    def index(self) -> dict[str, int]:
        """Every name (scalars and vectors) -> its (first) index."""
        return {**self.scalars, **self.vectors}


def kernel_source() -> str:
    """The text of the shipped ``suspension_kernel.c``.

    Returns
    -------
    str
        The C source, read from the package data.
    """
    return resources.files(__package__).joinpath(SOURCE_NAME).read_text(encoding="utf-8")


def parse_layout(source: str) -> KernelLayout:
    """Parse the parameter layout and sizes from the kernel's C source.

    Parameters
    ----------
    source : str
        The C source with the ``#define`` lines described in the module docstring.

    Returns
    -------
    KernelLayout
        The layout; ValueError when a size is missing, an index is used twice or the
        vector does not cover ``0 .. RIG_NPAR - 1`` exactly once.
    """
    scalars = {name: int(i) for name, i in _SCALAR.findall(source)}
    vectors = {name: int(i) for name, i in _VECTOR.findall(source)}
    sizes = {name: int(v) for name, v in _SIZE.findall(source)}
    missing = {"NPAR", "NSTATE", "NI", "NOUT"} - set(sizes)
    if missing:
        raise ValueError(f"kernel source defines no RIG_{', RIG_'.join(sorted(missing))}")
    if set(scalars) & set(vectors):
        raise ValueError(f"kernel parameters defined twice: {sorted(set(scalars) & set(vectors))}")
    used = sorted(list(scalars.values()) + [i0 + k for i0 in vectors.values() for k in range(3)])
    if used != list(range(sizes["NPAR"])):
        raise ValueError(f"kernel parameter indices do not cover 0..{sizes['NPAR'] - 1} exactly once")
    return KernelLayout(scalars=scalars, vectors=vectors, npar=sizes["NPAR"], nstate=sizes["NSTATE"],
                        ni=sizes["NI"], nout=sizes["NOUT"])


#: the layout of the shipped kernel
LAYOUT: KernelLayout = parse_layout(kernel_source())
#: name -> index (vectors: of the x component)
PIDX: dict[str, int] = LAYOUT.index
NPAR: int = LAYOUT.npar
NSTATE: int = LAYOUT.nstate
NI: int = LAYOUT.ni
NOUT: int = LAYOUT.nout
