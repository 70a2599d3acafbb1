"""The named QNILC methods (``iterate``'s ``variant:=``): the paper's, the default, and the steps between.

Each preset is a list of parts with their options (:mod:`.qnilcoptions`); what every part
measures and the figures behind it: docs/method.md. ``paper`` is the method as printed;
``safe`` adds an error-scaled estimating step and a trusted Broyden update; ``adaptive`` skips
the estimating playout while the last gain held; ``fast`` never plays one (the initial playout
measures the first gain, every step the next in hindsight); ``complex-band``, the default, is
``fast`` with a complex gain per band, backtracking, and the error shapers.
"""
from __future__ import annotations

from dataclasses import replace

from .gainrules import BandGainOptions
from .qnilcoptions import Estimating, ModelOptions, QnilcOptions, ScheduleOptions, StepMode
from .safeguard import SafeguardOptions
from .shapers import (BandChannelGainOptions, ChannelGainOptions, ContactOptions, DriftOptions, InitialShapeOptions,
                      NonlinearityGateOptions, WindowGainOptions)

PAPER = QnilcOptions()
SAFE = QnilcOptions(schedule=ScheduleOptions(step_mode=StepMode.ERROR_SCALED),
                    model=ModelOptions(min_energy=1e-2, trust=0.25))
FAST = replace(SAFE, schedule=ScheduleOptions(estimating=Estimating.HINDSIGHT, initial_estimate=True,
                                              step_mode=StepMode.ERROR_SCALED))

#: the default method: ``fast`` with these parts
COMPLEX_BAND = replace(
    FAST,
    model=ModelOptions(broyden=False),
    gains=BandGainOptions(initial_trust=0.5, fallback_gain=0.5, coherence_shrink=True),
    shapers=(InitialShapeOptions(share=0.4), NonlinearityGateOptions(threshold=0.1), WindowGainOptions(),
             ChannelGainOptions(), BandChannelGainOptions(), ContactOptions(), DriftOptions()),
    safeguard=SafeguardOptions(backtrack=True),
)

QNILC_PRESETS: dict[str, QnilcOptions] = {
    "paper": PAPER,
    "safe": SAFE,
    "adaptive": replace(SAFE, schedule=replace(SAFE.schedule, estimating=Estimating.ADAPTIVE)),
    "fast": FAST,
    "complex-band": COMPLEX_BAND,
}
DEFAULT_PRESET = "complex-band"
