"""The drive-file campaign, ROS-free: configuration, identification, update strategies, runner.

The data flow of one campaign, module by module:

* :mod:`.checks` — the one-line :class:`CampaignError` and the value checks every option uses;
* :mod:`.config` — :class:`CampaignConfig` (the defaults are ``iterate``'s: QNILC ``complex-band``);
* :mod:`.scales` — the campaign's own scales: every length and frequency from the band and the rig's rate;
* :mod:`.qnilcoptions` — :class:`QnilcOptions`, a QNILC method as its parts' options, checked together;
* :mod:`.presets` — the named methods :data:`QNILC_PRESETS` (``variant:=``);
* :mod:`.context` — the fixed frame: target with lead-in/out, drive taper, channel weights;
* :mod:`.rigcheck` — the target against the rig, before anything is played;
* :mod:`.identify` — white-pink noise, H1 estimate, the record impedance (public: ``identify``);
* :mod:`.strategy` — the update-strategy interface and the classical update (eq 3);
* :mod:`.qnilc` — the QNILC update (eqs 19, 22-26): one step as a pipeline of parts;
* :mod:`.pair` — what the parts of one step share: the played pair and its spectra;
* :mod:`.stepmemory` — what the step carries between playouts;
* :mod:`.shapers` — the error shapers (contact windows, window, channel and band channel gains,
  the first step's shape correction, the nonlinearity gate, drift);
* :mod:`.gainrules` — the step gain rule (one real gain, or a complex gain per band);
* :mod:`.safeguard` — rejecting a step that increased the error, replay and backtracking;
* :mod:`.limits` — keeping every drive inside the rig's limits;
* :mod:`.limitedchannels` — where drive limits bind, steps whose free drives leave the limited responses alone;
* :mod:`.driveends` — every drive played starts and ends at exactly zero;
* :mod:`.signoff` — the sign-off criteria (per-channel tolerance, damage and peak ratio bands);
* :mod:`.state` — the one explicit campaign state; :mod:`.checkpoint` — its file;
  :mod:`.validate` — a loaded checkpoint checked against itself, its parameters, the target and the rig;
* :mod:`.playouts` — playing a drive on a rig and checking the response;
* :mod:`.results` — playouts, iteration records, the result and the observer hooks;
* :mod:`.runner` — :func:`run_campaign`, the loop.
"""
from .checks import CampaignError
from .config import CampaignConfig, METHODS
from .gainrules import BandGainOptions, GlobalGainOptions
from .presets import DEFAULT_PRESET, QNILC_PRESETS
from .qnilcoptions import Estimating, ModelOptions, QnilcOptions, ScheduleOptions, StepMode
from .safeguard import SafeguardOptions
from .identify import campaign_impedance, identify
from .playouts import Rig, RigFailure
from .results import PURPOSES, CampaignResult, Failure, IterationRecord, Observer, Observers, Playout, playouts_total
from .runner import CampaignRunner, run_campaign
from .signoff import SignOff, SignOffError
from .checkpoint import load_state, save_state
from .state import CampaignState

__all__ = [
    "DEFAULT_PRESET", "METHODS", "QNILC_PRESETS", "CampaignConfig", "CampaignError", "Estimating",
    "QnilcOptions", "StepMode", "ScheduleOptions", "ModelOptions", "GlobalGainOptions", "BandGainOptions",
    "SafeguardOptions", "campaign_impedance", "identify", "Rig", "RigFailure", "PURPOSES",
    "CampaignResult", "CampaignRunner", "Failure", "IterationRecord", "Observer", "Observers", "Playout",
    "playouts_total", "run_campaign", "CampaignState", "load_state", "save_state", "SignOff", "SignOffError",
]
