"""The embedded default target: the loader and its channel names.

:func:`default_target` loads ``ilc_drivefile/data/default_target.rsp`` (RPC III,
FLOATING_POINT), shipped with the package.  The file is made by ``scripts/make_default_target``
from the physical model in ``scripts/road_target.py`` (not part of the runtime package): a
front-left wheel of a passenger car driven over an ISO 8608 class D road at 70 km/h while
braking, accelerating and changing lanes.  ``docs/default_target.md`` describes the model and
the record's statistics.
"""
from __future__ import annotations

from importlib import resources

from .records import TimeHistory
from .rpc3 import decode_rpc3

DEFAULT_TARGET_RESOURCE = "default_target.rsp"
DEFAULT_TARGET_CHANNELS = ("Fx_long", "Fy_lat", "Fz_vert")
DEFAULT_TARGET_UNITS = ("N", "N", "N")


def default_target() -> TimeHistory:
    """The embedded default target: 21 s, 256 Hz, channels Fx_long, Fy_lat, Fz_vert in N.

    Read with :mod:`importlib.resources` from the package ``ilc_drivefile.data``, so it is found
    in the source tree and when installed (also from a zip).

    Returns
    -------
    TimeHistory
        5376 samples x 3 channels; ``source`` is ``ilc_drivefile.data/default_target.rsp``.
    """
    ref = resources.files("ilc_drivefile.data").joinpath(DEFAULT_TARGET_RESOURCE)
    return decode_rpc3(ref.read_bytes(), source=f"ilc_drivefile.data/{DEFAULT_TARGET_RESOURCE}")
