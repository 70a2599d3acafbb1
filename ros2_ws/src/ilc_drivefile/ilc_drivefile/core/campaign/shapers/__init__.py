"""The QNILC error shapers: parts of the step that act on the error before Z (see :mod:`.base`).

=======================  ===================================================================
part                     what it does
=======================  ===================================================================
``initial-shape``        the first step also corrects a share of the initial playout's shape error
``nonlinearity-gate``    from the first step's pair: is the rig nonlinear at target level?
``window-gains``         the next error scaled per window and channel by the pair's hindsight gains
``channel-gains``        ... and per channel by its hindsight gain relative to the pooled one
``band-channel-gains``   the same per gain band and channel, on the error's spectrum
``contact-windows``      the next error scaled down where a stop answered far more than predicted
``drift``                a rig's gain change per playout, out of the pairs and into the next step
=======================  ===================================================================
"""
from __future__ import annotations

from .base import Shaper, ShaperOptions
from .channelgains import BandChannelGainOptions, BandChannelGains, ChannelGainOptions, ChannelGains
from .contact import ContactOptions, ContactWindows
from .drift import Drift, DriftOptions
from .gate import NonlinearityGate, NonlinearityGateOptions
from .initialshape import InitialShape, InitialShapeOptions
from .windowgains import WindowGainOptions, WindowGains

#: part name -> (its options, the shaper)
SHAPERS: dict[str, tuple[type[ShaperOptions], type[Shaper]]] = {
    o.part: (o, s) for o, s in (
        (InitialShapeOptions, InitialShape), (NonlinearityGateOptions, NonlinearityGate),
        (WindowGainOptions, WindowGains), (ChannelGainOptions, ChannelGains),
        (BandChannelGainOptions, BandChannelGains), (ContactOptions, ContactWindows),
        (DriftOptions, Drift))}

__all__ = ["SHAPERS", "Shaper", "ShaperOptions", "InitialShapeOptions", "NonlinearityGateOptions",
           "WindowGainOptions", "ChannelGainOptions", "BandChannelGainOptions", "ContactOptions", "DriftOptions"]
