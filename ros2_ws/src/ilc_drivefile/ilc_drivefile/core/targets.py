"""The embedded default targets: the loaders and their channel names.

:func:`default_target` loads ``ilc_drivefile/data/default_target.rsp`` (RPC III,
FLOATING_POINT), shipped with the package: a front-left wheel of a passenger car driven over an
ISO 8608 class D road at 70 km/h while braking, accelerating and changing lanes (3 channels).
:func:`full_vehicle_target` loads ``full_vehicle_target.rsp``: the same drive on all four
wheels of the car (12 channels).  :func:`default_target_for` picks the shipped target whose
channel names are a rig's response channels.  The files are made by
``scripts/make_default_target`` from the physical models in ``scripts/road_target.py`` and
``scripts/vehicle_target.py`` (not part of the runtime package); ``docs/default_target.md``
describes the models and the records' statistics.
"""
from __future__ import annotations

from importlib import resources
from typing import Sequence

from .records import TimeHistory
from .rpc3 import decode_rpc3

DEFAULT_TARGET_RESOURCE = "default_target.rsp"
DEFAULT_TARGET_CHANNELS = ("Fx_long", "Fy_lat", "Fz_vert")
DEFAULT_TARGET_UNITS = ("N", "N", "N")
FULL_VEHICLE_TARGET_RESOURCE = "full_vehicle_target.rsp"
#: the wheels of the full-vehicle target, in channel order
FULL_VEHICLE_CORNERS = ("FL", "FR", "RL", "RR")
FULL_VEHICLE_TARGET_CHANNELS = tuple(f"{c}_{n}" for c in FULL_VEHICLE_CORNERS for n in DEFAULT_TARGET_CHANNELS)
FULL_VEHICLE_TARGET_UNITS = ("N",) * len(FULL_VEHICLE_TARGET_CHANNELS)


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


def full_vehicle_target() -> TimeHistory:
    """The embedded full-vehicle target: 21 s, 256 Hz, 12 spindle forces in N.

    Channels ``FL_Fx_long``, ``FL_Fy_lat``, ``FL_Fz_vert``, then FR, RL, RR alike; read like
    :func:`default_target`.

    Returns
    -------
    TimeHistory
        5376 samples x 12 channels; ``source`` is ``ilc_drivefile.data/full_vehicle_target.rsp``.
    """
    ref = resources.files("ilc_drivefile.data").joinpath(FULL_VEHICLE_TARGET_RESOURCE)
    return decode_rpc3(ref.read_bytes(), source=f"ilc_drivefile.data/{FULL_VEHICLE_TARGET_RESOURCE}")


def default_target_for(response_channels: Sequence[str] = ()) -> TimeHistory:
    """The shipped target for a rig with these response channels.

    Parameters
    ----------
    response_channels : sequence of str
        The rig's response channel names (in any order).

    Returns
    -------
    TimeHistory
        :func:`full_vehicle_target` when the names are its channels, else :func:`default_target`
        (which a rig with other channels then refuses by name, as before).
    """
    if set(response_channels) == set(FULL_VEHICLE_TARGET_CHANNELS):
        return full_vehicle_target()
    return default_target()
