"""The kernels' parameter and state layouts, parsed from ``suspension_kernel.c`` and ``vehicle_kernel.c``.

The C files are the one place the layouts are written.  The corner (``suspension_kernel.c``):
``#define NAME p[i]`` (a scalar) and ``#define NAME(i) p[i0 + (i)]`` (a per-axis vector of
three), plus the sizes ``RIG_NPAR``, ``RIG_NSTATE``, ``RIG_NI`` and ``RIG_NOUT``;
:func:`parse_layout` reads them.  The full vehicle (``vehicle_kernel.c``): four corner blocks
of that layout, then the body's ``#define NAME q[i]`` scalars and the sizes ``VEH_NCORNER`` and
``VEH_NBODY``; :func:`parse_vehicle_layout` reads them.  The module constants below are the
layouts of the shipped files, so the Python twins and :mod:`rig_sim.core.params` /
:mod:`rig_sim.core.vehicle_params` index the vectors exactly as the C code does.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources

#: file name of the corner kernel's source inside this package
SOURCE_NAME = "suspension_kernel.c"
#: file name of the full-vehicle kernel's source (it includes the corner's)
VEHICLE_SOURCE_NAME = "vehicle_kernel.c"

_SCALAR = re.compile(r"^#define\s+([A-Z][A-Z0-9_]*)\s+p\[(\d+)\]", re.MULTILINE)
_VECTOR = re.compile(r"^#define\s+([A-Z][A-Z0-9_]*)\(i\)\s+p\[(\d+)\s*\+\s*\(i\)\]", re.MULTILINE)
_SIZE = re.compile(r"^#define\s+RIG_(NPAR|NSTATE|NI|NOUT)\s+(\d+)", re.MULTILINE)
_BODY = re.compile(r"^#define\s+([A-Z][A-Z0-9_]*)\s+q\[(\d+)\]", re.MULTILINE)
_VEH_SIZE = re.compile(r"^#define\s+VEH_(NCORNER|NBODY)\s+(\d+)", re.MULTILINE)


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


@dataclass(frozen=True)
class VehicleLayout:
    """The full-vehicle kernel's layout: corner blocks, then the body's parameters and states."""

    corner: KernelLayout      #: the layout of each corner block
    body: dict[str, int]      #: body parameter name -> index in the body block
    ncorner: int              #: corner blocks (FL, FR, RL, RR)
    nbody: int                #: length of the body block

    @property
    def npar(self) -> int:
        """Length of the parameter vector: corner blocks, then the body block."""
        return self.ncorner * self.corner.npar + self.nbody

    @property
    def nstate(self) -> int:
        """Length of the state vector: corner blocks, then the body's six states."""
        return self.ncorner * self.corner.nstate + 6

    @property
    def nout(self) -> int:
        """Outputs per controller step: each corner's, then body heave, roll, pitch."""
        return self.ncorner * self.corner.nout + 3

    @property
    def body_offset(self) -> int:
        """Index of the body block in the parameter vector."""
        return self.ncorner * self.corner.npar


def kernel_source(name: str = SOURCE_NAME) -> str:
    """The text of a shipped kernel source.

    Parameters
    ----------
    name : str
        :data:`SOURCE_NAME` (default) or :data:`VEHICLE_SOURCE_NAME`.

    Returns
    -------
    str
        The C source, read from the package data.
    """
    return resources.files(__package__).joinpath(name).read_text(encoding="utf-8")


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


def parse_vehicle_layout(source: str, corner: KernelLayout) -> VehicleLayout:
    """Parse the body layout and sizes from the full-vehicle kernel's C source.

    Parameters
    ----------
    source : str
        The C source of ``vehicle_kernel.c``.
    corner : KernelLayout
        The corner layout its blocks follow.

    Returns
    -------
    VehicleLayout
        The layout; ValueError when a size is missing or the body indices do not cover
        ``0 .. VEH_NBODY - 1`` exactly once.
    """
    body = {name: int(i) for name, i in _BODY.findall(source)}
    sizes = {name: int(v) for name, v in _VEH_SIZE.findall(source)}
    missing = {"NCORNER", "NBODY"} - set(sizes)
    if missing:
        raise ValueError(f"vehicle kernel source defines no VEH_{', VEH_'.join(sorted(missing))}")
    if sorted(body.values()) != list(range(sizes["NBODY"])):
        raise ValueError(f"body parameter indices do not cover 0..{sizes['NBODY'] - 1} exactly once")
    if set(body) & set(corner.index):
        raise ValueError(f"body parameters named like corner ones: {sorted(set(body) & set(corner.index))}")
    return VehicleLayout(corner=corner, body=body, ncorner=sizes["NCORNER"], nbody=sizes["NBODY"])


#: the layout of the shipped corner kernel
LAYOUT: KernelLayout = parse_layout(kernel_source())
#: name -> index (vectors: of the x component)
PIDX: dict[str, int] = LAYOUT.index
NPAR: int = LAYOUT.npar
NSTATE: int = LAYOUT.nstate
NI: int = LAYOUT.ni
NOUT: int = LAYOUT.nout
#: the layout of the shipped full-vehicle kernel
VEHICLE_LAYOUT: VehicleLayout = parse_vehicle_layout(kernel_source(VEHICLE_SOURCE_NAME), LAYOUT)
