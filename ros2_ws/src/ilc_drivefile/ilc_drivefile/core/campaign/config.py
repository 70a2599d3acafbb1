"""What a campaign is asked to do: CampaignConfig, the QNILC options and the named presets.

``CampaignConfig()`` is what ``iterate`` does by default: QNILC with the ``complex-band`` preset.
Every value is checked when the config is made (:class:`CampaignError`, one line naming the
field), so a bad configuration is refused before anything is played.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from typing import Any, Optional, Sequence

import numpy as np

from .signoff import SignOff, SignOffError


class CampaignError(ValueError):
    """A campaign cannot start: bad configuration or target (one line naming the field)."""


class StepMode(str, Enum):
    """QNILC estimating step lambda (eq 22): fixed, or scaled with the error (IV-C's remark)."""

    FIXED = "fixed"
    ERROR_SCALED = "error-scaled"


class GainMode(str, Enum):
    """How many learning gains a QNILC step has: one (the paper), one per band, one per channel,
    or ``local``: one per time window (or per response channel and window), applied to the error
    before Z (:mod:`.localgain`)."""

    GLOBAL = "global"
    BAND = "band"
    CHANNEL = "channel"
    LOCAL = "local"


class Estimating(str, Enum):
    """When QNILC plays an estimating playout (eq 22) before a step.

    ``always`` (the paper); ``adaptive``: skip it while the last step's hindsight gain
    confirms the gain used; ``hindsight``: never, play the last step's hindsight gain (the
    safeguard backs it).
    """

    ALWAYS = "always"
    ADAPTIVE = "adaptive"
    HINDSIGHT = "hindsight"


METHODS = ("classical", "qnilc")


def _check(name: str, ok: bool, value: Any) -> None:
    if not ok:
        raise CampaignError(f"{name}: invalid value {_plain(value)}")


def _plain(value: Any) -> str:
    """A value as a user typed it: plain numbers (never ``np.float64(...)``), quoted strings."""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return repr(int(value))
    if isinstance(value, (tuple, list, np.ndarray)):
        return "[" + ", ".join(_plain(v) for v in value) + "]"
    return repr(value)


def _finite(x: Any) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _enum(cls: type[Enum], name: str, value: Any) -> Any:
    try:
        return cls(value)
    except ValueError:
        allowed = ", ".join(str(m.value) for m in cls)  # type: ignore[attr-defined]
        raise CampaignError(f"{name}: must be one of {allowed}, got {_plain(value)}") from None


@dataclass(frozen=True)
class QnilcOptions:
    """The QNILC method's options (section IV and what the project measured; README).

    Parameters
    ----------
    step : float
        Estimating step lambda of eq 22.
    step_mode : StepMode
        ``fixed`` lambda, or ``error-scaled``: lambda_k = min(1, lambda ||e_0|| / ||e_k||).
    max_gain : float
        Estimated gains are clipped to [0, max_gain].
    safeguard : bool
        Reject a step that increases the total error, learn from it, replay it with the gain
        the rejected playout measured.
    broyden : bool
        Update the impedance with Broyden's method (eq 19) after every step (off in the
        default ``complex-band``: there the band gains do the learning, see
        :data:`QNILC_PRESETS`).
    broyden_min_energy : float
        Skip lines whose drive-step energy is below this fraction of the largest line's.
    broyden_trust : float
        Skip lines where |s - Z dy| > trust |s| (noise, nonlinear products).
    gain_mode : GainMode
        One gain, a gain per band of ``gain_bands``, or per channel.
    gain_bands : tuple of float
        Band edges in Hz for ``gain_mode=band``.
    estimating : Estimating
        When an estimating playout is played (see :class:`Estimating`).
    adaptive_tolerance : float
        ``adaptive``: skip the estimating playout when |alpha*/alpha - 1| is below this.
    initial_estimate : bool
        The initial 10 % playout is the first estimating playout (along Z r from rest).
    initial_trust : float
        ``initial_estimate``: how far the first step trusts the gains the initial playout
        measured, 0..1. The step plays alpha^t (for a complex gain |alpha|^t at t arg alpha):
        1 = as measured (eq 26 on the initial pair), 0 = the model's gain 1, 0.5 their
        geometric mean. Both the initial playout and the identification are made below the
        target level, and on the zoo they err in opposite directions (docs/convergence.md).
    initial_overshoot : float
        ``initial_trust`` < 1: the shrunk first gain is at most this many times the measured
        one, so the response the initial pair predicts for the first step is at most this
        many times the target (>= 1).
    initial_shape : float
        ``initial_estimate`` with complex band gains: the share of the initial playout's
        *shape error* the first step corrects too, 0..1 (0: none). e_s = r / alpha_b - y0 / level
        is what the initial playout extrapolated to target level leaves beyond the pair's gain
        per band (:mod:`~ilc_drivefile.core.initialshape`); the first step adds this share of
        Z e_s, at its own gains. On the full vehicle it is the coupling the band gains cannot
        learn (docs/convergence.md, item 9 of "The default method").
    second_secant : bool
        The estimating pair updates the impedance too.
    complex_gain : bool
        ``global``/``band``: the gain is complex, as eq 20 states (alpha in C): a gain and a
        phase per band, the complex line search of eq 21 on the measured pair.
    gain_window_s : float
        ``gain_mode=local``: spacing of the gain windows' centres is half of this, s.
    local_per_channel : bool
        ``gain_mode=local``: a gain per response channel and window instead of one per window
        (measured: a trap on coupled rigs, see :mod:`.localgain`).
    backtrack : bool
        After a rejected step that its own hindsight gain could not rescue, halve the step along
        the same direction (Armijo-style backtracking) instead of stopping; stop only when a
        step halved ``max_halvings`` times still increases the error (no descent along Z e).
    max_halvings : int
        ``backtrack``: how often a step may be halved.
    fallback_gain : float
        With complex gains, the classical gain played where the measured gains give no step:
        with ``backtrack`` the first halving plays ``fallback_gain`` x Z e (a real gain in every
        band, the learned phases dropped) and the later ones halve that; a band whose hindsight
        gain collapsed to zero plays it on the next step. 0 = neither: the complex step itself is
        halved, a band at zero stays there. Halving a step whose phase rotation is wrong never
        makes it descend; the model's own direction does whenever the model's phase is within
        90 degrees of the rig's.
    coherence_shrink : bool
        Complex gains with ``fallback_gain``: the next step's gain in band b is
        w_b x (its hindsight gain) + (1 - w_b) x ``fallback_gain``, with w_b rising linearly
        from 0 to 1 as rho_b goes through ``coherence_trust``; rho_b is the squared coherence of
        the played step's response change with the error in that band (the fraction of the
        band's error the best gain along the step removes): where the pair explains little,
        its gain and phase are mostly noise.
    coherence_trust : tuple of float
        ``coherence_shrink``: (lo, hi), 0 <= lo < hi <= 1: at rho_b <= lo the classical
        ``fallback_gain``, at rho_b >= hi the hindsight gain as measured.
    secant_memory : int
        > 0: the multisecant step (:mod:`.secant`) over the last this many playout pairs.
    secant_ridge : float
        Ridge weight of the multisecant least squares, relative to the mean pair energy.
    contact_scaling : bool
        Where the last accepted step's response change was ``contact_threshold`` times (or
        more) what the step was predicted to change, in a few windows of ``contact_window_s``
        of a channel (a stiff stop in contact at a few road events), the next step's error is
        scaled down there by that factor before Z (:mod:`.contact`); elsewhere, and on rigs
        without such windows, nothing changes.
    contact_window_s : float
        ``contact_scaling``: window length, s (> 0).
    contact_threshold : float
        ``contact_scaling``: the local amplification, relative to the channel's own, that marks
        a contact window (> 1).
    window_gains : bool
        Band gains: on a rig whose first step showed it nonlinear (``nonlinearity_threshold``),
        the next step's error is scaled per response channel and window of ``window_gain_s``
        by the last accepted step's hindsight gain there relative to the channel's
        (:mod:`.windowgain`): less where the step overshot, more where it fell short. From the
        first step's pair on (its gains in ``first_window_gain_range``); once they are in
        force the contact windows are not searched for any more (the first step's pair still
        is). A
        campaign started from a given drive has no planned first step, so no index: none.
    window_gain_s : float
        ``window_gains``: window length, s (> 0).
    window_gain_range : tuple of float
        ``window_gains``: (lo, hi), 0 < lo <= 1 <= hi, the range of a window's relative gain.
    first_window_gain_range : tuple of float
        ``window_gains``: the same for the gains from the planned first step's pair, which
        played from 10 % to full level at once and is trusted less.
    nonlinearity_threshold : float
        ``window_gains``: used only when, in some response channel, at least this share of the
        first step's response is not a per-band multiple of the initial playout's (0..1).
    channel_gains : bool
        ``window_gains``: the window gains are also scaled per response channel by the last
        accepted step's hindsight gain in that channel relative to the pooled one, where the
        step moved the channel along its error (``channel_coherence``) and the previous pair's
        ratio was on the same side of 1 (:func:`.windowgain.channel_gains`).
    band_channel_gains : bool
        ``window_gains``: the same ratio per gain band and channel, from the second pair on
        (the first one's level change would set it), applied to the error's spectrum before Z.
    channel_gain_range : tuple of float
        ``channel_gains``, ``band_channel_gains``: (lo, hi), 0 < lo <= 1 <= hi, the range of a
        channel's ratio.
    channel_coherence : float
        ``channel_gains``, ``band_channel_gains``: the least squared coherence of a channel's error and response
        change for its ratio to be used (0..1).
    """

    step: float = 0.1
    step_mode: StepMode = StepMode.FIXED
    max_gain: float = 2.0
    safeguard: bool = True
    broyden: bool = True
    broyden_min_energy: float = 1e-4
    broyden_trust: float = math.inf
    gain_mode: GainMode = GainMode.GLOBAL
    gain_bands: tuple[float, ...] = (0.0, 1.0, 3.0, 8.0, 16.0, 50.0)
    estimating: Estimating = Estimating.ALWAYS
    adaptive_tolerance: float = 0.25
    initial_estimate: bool = False
    initial_trust: float = 1.0
    initial_overshoot: float = 1.25
    initial_shape: float = 0.0
    second_secant: bool = False
    complex_gain: bool = False
    gain_window_s: float = 2.0
    local_per_channel: bool = False
    backtrack: bool = False
    max_halvings: int = 4
    fallback_gain: float = 0.0
    coherence_shrink: bool = False
    coherence_trust: tuple[float, float] = (0.3, 0.6)
    secant_memory: int = 0
    secant_ridge: float = 1e-2
    contact_scaling: bool = False
    contact_window_s: float = 0.125
    contact_threshold: float = 1.5
    window_gains: bool = False
    window_gain_s: float = 0.5
    window_gain_range: tuple[float, float] = (0.5, 2.0)
    first_window_gain_range: tuple[float, float] = (0.8, 1.25)
    nonlinearity_threshold: float = 0.1
    channel_gains: bool = False
    band_channel_gains: bool = False
    channel_gain_range: tuple[float, float] = (0.5, 2.0)
    channel_coherence: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "step_mode", _enum(StepMode, "step_mode", self.step_mode))
        object.__setattr__(self, "gain_mode", _enum(GainMode, "gain_mode", self.gain_mode))
        object.__setattr__(self, "estimating", _enum(Estimating, "estimating", self.estimating))
        object.__setattr__(self, "gain_bands", tuple(float(b) for b in self.gain_bands))
        ct = self.coherence_trust
        _check("coherence_trust", isinstance(ct, (tuple, list)) and len(ct) == 2 and all(map(_finite, ct))
               and 0 <= ct[0] < ct[1] <= 1, ct)
        object.__setattr__(self, "coherence_trust", (float(ct[0]), float(ct[1])))
        for name in ("window_gain_range", "first_window_gain_range", "channel_gain_range"):
            wr = getattr(self, name)
            _check(name, isinstance(wr, (tuple, list)) and len(wr) == 2 and all(map(_finite, wr))
                   and 0 < wr[0] <= 1 <= wr[1], wr)
            object.__setattr__(self, name, (float(wr[0]), float(wr[1])))
        _check("step", _finite(self.step) and 0 < self.step <= 1, self.step)
        _check("max_gain", _finite(self.max_gain) and self.max_gain > 0, self.max_gain)
        _check("broyden_min_energy", _finite(self.broyden_min_energy) and 0 <= self.broyden_min_energy < 1,
               self.broyden_min_energy)
        _check("broyden_trust", self.broyden_trust > 0, self.broyden_trust)
        _check("adaptive_tolerance", _finite(self.adaptive_tolerance) and self.adaptive_tolerance > 0,
               self.adaptive_tolerance)
        _check("initial_trust", _finite(self.initial_trust) and 0 <= self.initial_trust <= 1, self.initial_trust)
        _check("initial_shape", _finite(self.initial_shape) and 0 <= self.initial_shape <= 1, self.initial_shape)
        _check("initial_overshoot", isinstance(self.initial_overshoot, (int, float, np.integer, np.floating))
               and not math.isnan(self.initial_overshoot) and self.initial_overshoot >= 1, self.initial_overshoot)
        _check("gain_window_s", _finite(self.gain_window_s) and self.gain_window_s > 0, self.gain_window_s)
        _check("max_halvings", isinstance(self.max_halvings, (int, np.integer)) and 0 <= self.max_halvings <= 20,
               self.max_halvings)
        _check("fallback_gain", _finite(self.fallback_gain) and 0 <= self.fallback_gain <= self.max_gain,
               self.fallback_gain)
        _check("secant_memory", isinstance(self.secant_memory, (int, np.integer)) and 0 <= self.secant_memory <= 32,
               self.secant_memory)
        _check("secant_ridge", _finite(self.secant_ridge) and self.secant_ridge > 0, self.secant_ridge)
        _check("contact_window_s", _finite(self.contact_window_s) and self.contact_window_s > 0,
               self.contact_window_s)
        _check("contact_threshold", _finite(self.contact_threshold) and self.contact_threshold > 1,
               self.contact_threshold)
        _check("window_gain_s", _finite(self.window_gain_s) and self.window_gain_s > 0, self.window_gain_s)
        _check("nonlinearity_threshold", _finite(self.nonlinearity_threshold)
               and 0 <= self.nonlinearity_threshold <= 1, self.nonlinearity_threshold)
        _check("channel_coherence", _finite(self.channel_coherence) and 0 <= self.channel_coherence <= 1,
               self.channel_coherence)
        bands = self.gain_bands
        _check("gain_bands", len(bands) >= 2 and all(map(_finite, bands)) and all(np.diff(bands) > 0), bands)

    def as_dict(self) -> dict[str, Any]:
        """Plain values (enums as strings), for summaries and checkpoints."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.value if isinstance(v, Enum) else (list(v) if isinstance(v, tuple) else v)
        return out


_SAFE = QnilcOptions(step_mode=StepMode.ERROR_SCALED, broyden_min_energy=1e-2, broyden_trust=0.25)

#: Named QNILC presets, measured by scripts/benchmark_convergence (README: "Classical ILC and
#: QNILC: measured"). ``paper`` is the method as printed; ``complex-band`` is the default: the
#: ``fast`` schedule (no estimating playouts: the initial playout and then every step measure
#: the next gain in hindsight) with a complex gain per band (eq 20 takes alpha in C: a gain
#: and a phase per band 0-1-3-8-16-50 Hz), backtracking after a rejected step (from the
#: classical step 0.5 Z e on), a first step whose gain is the geometric mean of the
#: initial playout's and the model's, and no Broyden update: Z stays the identified model
#: (measured on 183 zoo, variant and road cases: faster without it on 20, slower on 1; with it
#: a sharp mode's per-line secants, smeared by the record's leakage, corrupt Z there and a linear
#: rig with a zeta = 0.005 mode took 12 playouts against classical 0.625's 7), and contact
#: windows (:mod:`.contact`: where a stiff stop made a few windows answer far more than
#: predicted, the next error is scaled down there before Z; a 25 mm rebound stop 13 -> 9
#: playouts, bump-stop and reference 8 -> 7; on the other zoo, variant and 108 road cases one
#: playout gained and one lost). ``complex``
#: (one complex gain), ``local`` (a gain per time window, :mod:`.localgain`) and ``secant``
#: (the multisecant step, :mod:`.secant`) are what else was tried, kept as options.
QNILC_PRESETS: dict[str, QnilcOptions] = {
    "paper": QnilcOptions(),
    "safe": _SAFE,
    "safe-band": replace(_SAFE, gain_mode=GainMode.BAND),
    "safe-channel": replace(_SAFE, gain_mode=GainMode.CHANNEL),
    "second-secant": replace(_SAFE, second_secant=True),
    "adaptive": replace(_SAFE, estimating=Estimating.ADAPTIVE),
    "fast": replace(_SAFE, initial_estimate=True, estimating=Estimating.HINDSIGHT),
    "fast-band": replace(_SAFE, initial_estimate=True, estimating=Estimating.HINDSIGHT, gain_mode=GainMode.BAND),
    "secant": replace(_SAFE, initial_estimate=True, estimating=Estimating.HINDSIGHT, secant_memory=3,
                      backtrack=True),
    "local": replace(_SAFE, initial_estimate=True, estimating=Estimating.HINDSIGHT, gain_mode=GainMode.LOCAL,
                     backtrack=True),
    "complex": replace(_SAFE, initial_estimate=True, estimating=Estimating.HINDSIGHT, complex_gain=True,
                       backtrack=True, fallback_gain=0.5),
    "complex-band": replace(_SAFE, initial_estimate=True, estimating=Estimating.HINDSIGHT, gain_mode=GainMode.BAND,
                            complex_gain=True, backtrack=True, initial_trust=0.5, initial_shape=0.4, fallback_gain=0.5,
                            coherence_shrink=True, broyden=False, contact_scaling=True, window_gains=True,
                            channel_gains=True, band_channel_gains=True),
}
DEFAULT_PRESET = "complex-band"


@dataclass(frozen=True)
class CampaignConfig:
    """Parameters of a drive-file campaign; the defaults are ``iterate``'s (README table).

    Parameters
    ----------
    method : str
        ``qnilc`` (section IV) or ``classical`` (eq 3).
    gain : float
        Classical learning gain alpha (eq 3).
    qnilc : QnilcOptions
        The QNILC options; :data:`QNILC_PRESETS` holds the named ones (default ``complex-band``).
    max_iterations : int
        Iteration playouts after the initial one (k = 1 .. max_iterations).
    tolerance_pct : float
        Stop when every channel's relative RMS error (eq 39) is below this, %.
    initial_level : float
        Initial drive u0 = level * Z r (10 % for specimen safety, as in the paper).
    band : tuple of float
        Excitation and correction band, Hz; Z is zero above it and held quasi-static below.
    identification_s, identification_level, identification_rms, f_corner, nfft :
        White-pink identification noise: length (s), RMS as a fraction of the rig's drive
        limits (or ``identification_rms`` per drive channel), white/pink corner (Hz), H1
        segment length.
    rcond : float
        SVD truncation of the impedance (eq 2), relative to the largest singular value.
    lead_s : float
        Tapered lead-in and lead-out of every drive, s.
    seed : int
        Seed of the identification noise.
    signoff : SignOff
        Further sign-off criteria (per-channel tolerances, damage and peak ratio bands); the
        campaign stops when all of them and ``tolerance_pct`` hold (:mod:`.signoff`).
    """

    method: str = "qnilc"
    gain: float = 0.5
    qnilc: QnilcOptions = field(default_factory=lambda: QNILC_PRESETS[DEFAULT_PRESET])
    max_iterations: int = 10
    tolerance_pct: float = 1.0
    initial_level: float = 0.1
    band: tuple[float, float] = (0.25, 50.0)
    identification_s: float = 64.0
    identification_level: float = 0.1
    identification_rms: Optional[Sequence[float]] = None
    f_corner: float = 5.0
    nfft: int = 1024
    rcond: float = 1e-3
    lead_s: float = 1.0
    seed: int = 0
    signoff: SignOff = field(default_factory=SignOff)

    def __post_init__(self) -> None:
        if isinstance(self.signoff, dict):
            try:
                object.__setattr__(self, "signoff", SignOff.from_dict(self.signoff))
            except (SignOffError, TypeError) as exc:
                raise CampaignError(str(exc)) from None
        if not isinstance(self.signoff, SignOff):
            raise CampaignError(f"signoff: expected SignOff, got {type(self.signoff).__name__}")
        if self.method not in METHODS:
            raise CampaignError(f"method: must be one of {', '.join(METHODS)}, got {_plain(self.method)}")
        if not isinstance(self.qnilc, QnilcOptions):
            raise CampaignError(f"qnilc: expected QnilcOptions, got {type(self.qnilc).__name__}")
        band = tuple(float(b) for b in self.band)
        object.__setattr__(self, "band", band)
        _check("gain", _finite(self.gain) and self.gain > 0, self.gain)
        _check("max_iterations", isinstance(self.max_iterations, (int, np.integer)) and self.max_iterations >= 0,
               self.max_iterations)
        _check("tolerance_pct", _finite(self.tolerance_pct) and self.tolerance_pct > 0, self.tolerance_pct)
        _check("initial_level", _finite(self.initial_level) and 0 < self.initial_level <= 1, self.initial_level)
        _check("band", len(band) == 2 and all(map(_finite, band)) and 0 <= band[0] < band[1], band)
        _check("identification_s", _finite(self.identification_s) and self.identification_s > 0,
               self.identification_s)
        _check("identification_level", _finite(self.identification_level) and 0 < self.identification_level <= 1,
               self.identification_level)
        if self.identification_rms is not None:
            rms = np.asarray(self.identification_rms, dtype=np.float64).ravel()
            _check("identification_rms", rms.size > 0 and bool(np.all(np.isfinite(rms) & (rms > 0))),
                   self.identification_rms)
        _check("f_corner", _finite(self.f_corner) and self.f_corner > 0, self.f_corner)
        _check("nfft", isinstance(self.nfft, (int, np.integer)) and self.nfft >= 16, self.nfft)
        _check("rcond", _finite(self.rcond) and 0 < self.rcond < 1, self.rcond)
        _check("lead_s", _finite(self.lead_s) and self.lead_s >= 0, self.lead_s)
        _check("seed", isinstance(self.seed, (int, np.integer)) and 0 <= self.seed < 2**63, self.seed)

    @property
    def updates_impedance(self) -> bool:
        """Whether the impedance changes after it is built from the identification (QNILC with
        Broyden's update, eq 19); otherwise it is :func:`~.identify.campaign_impedance` of the
        estimate throughout, and a checkpoint need not store it."""
        return self.method == "qnilc" and bool(self.qnilc.broyden)

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> "CampaignConfig":
        """QNILC with the named preset of :data:`QNILC_PRESETS`; ``overrides`` set other fields."""
        if name not in QNILC_PRESETS:
            raise CampaignError(f"variant: must be one of {', '.join(QNILC_PRESETS)}, got {_plain(name)}")
        return cls(method="qnilc", qnilc=QNILC_PRESETS[name], **overrides)

    def as_dict(self) -> dict[str, Any]:
        """Plain values (QNILC options nested), for summaries and checkpoints."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (QnilcOptions, SignOff)):
                v = v.as_dict()
            elif isinstance(v, tuple):
                v = list(v)
            elif f.name == "identification_rms" and v is not None:
                v = [float(x) for x in v]
            out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "CampaignConfig":
        """The inverse of :meth:`as_dict`."""
        v = dict(values)
        if isinstance(v.get("qnilc"), dict):
            q = dict(v["qnilc"])
            if "gain_bands" in q:
                q["gain_bands"] = tuple(q["gain_bands"])
            v["qnilc"] = QnilcOptions(**q)
        if "band" in v:
            v["band"] = tuple(v["band"])
        return cls(**v)
