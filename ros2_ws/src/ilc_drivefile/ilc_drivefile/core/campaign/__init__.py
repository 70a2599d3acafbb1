"""The drive-file campaign, ROS-free: configuration, identification, update strategies, runner.

The data flow of one campaign, module by module:

* :mod:`.config` — :class:`CampaignConfig` (the defaults are ``iterate``'s: QNILC ``complex-band``),
  :class:`QnilcOptions` and the named :data:`QNILC_PRESETS`;
* :mod:`.context` — the fixed frame: target with lead-in/out, drive taper, channel weights;
* :mod:`.identify` — white-pink noise, H1 estimate, the record impedance (public: ``identify``);
* :mod:`.strategy` — the update-strategy interface and the classical update (eq 3);
* :mod:`.qnilc` — the QNILC update (eqs 19, 22-26) with its gain modes and estimating policies;
* :mod:`.localgain` — hindsight gains per time window, applied to the error before Z (``local``);
* :mod:`.secant` — the multisecant step over the recent playouts (``secant``);
* :mod:`.signoff` — the sign-off criteria (per-channel tolerance, damage and peak ratio bands);
* :mod:`.state` — the one explicit campaign state and its checkpoint file;
* :mod:`.playouts` — playing a drive on a rig and checking the response;
* :mod:`.results` — playouts, iteration records, the result and the observer hooks;
* :mod:`.runner` — :func:`run_campaign`, the loop.
"""
from .config import (DEFAULT_PRESET, METHODS, QNILC_PRESETS, CampaignConfig, CampaignError, Estimating, GainMode,
                     QnilcOptions, StepMode)
from .identify import campaign_impedance, identify
from .playouts import Rig, RigFailure
from .results import PURPOSES, CampaignResult, Failure, IterationRecord, Observer, Observers, Playout, playouts_total
from .runner import CampaignRunner, run_campaign
from .signoff import SignOff, SignOffError
from .state import CampaignState, load_state, save_state

__all__ = [
    "DEFAULT_PRESET", "METHODS", "QNILC_PRESETS", "CampaignConfig", "CampaignError", "Estimating", "GainMode",
    "QnilcOptions", "StepMode", "campaign_impedance", "identify", "Rig", "RigFailure", "PURPOSES",
    "CampaignResult", "CampaignRunner", "Failure", "IterationRecord", "Observer", "Observers", "Playout",
    "playouts_total", "run_campaign", "CampaignState", "load_state", "save_state", "SignOff", "SignOffError",
]
