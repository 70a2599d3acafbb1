"""What a campaign is asked to do: CampaignConfig (the QNILC method's options: :mod:`.qnilcoptions`).

``CampaignConfig()`` is what ``iterate`` does by default: QNILC with the ``complex-band`` preset
(:mod:`.presets`). Every value is checked when the config is made (:class:`CampaignError`, one
line naming the field), so a bad configuration is refused before anything is played.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Optional, Sequence

import numpy as np

from .checks import CampaignError, check as _check, finite as _finite, plain as _plain
from .presets import DEFAULT_PRESET, QNILC_PRESETS
from .qnilcoptions import QnilcOptions
from .scales import CampaignScales, campaign_scales
from .signoff import SignOff, SignOffError

__all__ = ["CampaignConfig", "CampaignError", "METHODS", "QnilcOptions", "QNILC_PRESETS", "DEFAULT_PRESET"]

METHODS = ("classical", "qnilc")



@dataclass(frozen=True)
class CampaignConfig:
    """Parameters of a drive-file campaign; the defaults are ``iterate``'s (docs/parameters.md).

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
        White-pink identification noise: length (s; 0 = 16 H1 segments), RMS as a fraction of
        the rig's drive limits (or ``identification_rms`` per drive channel), white/pink corner
        (Hz; 0 = a tenth of the band's upper edge), H1 segment length (0 = the power of two
        that resolves the band, :mod:`.scales`).
    rcond : float
        SVD truncation of the impedance (eq 2), relative to the largest singular value.
    lead_s : float or None
        Tapered lead-in and lead-out of every drive, s; None = a quarter period of the band's
        lowest resolved frequency (:mod:`.scales`).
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
    identification_s: float = 0.0
    identification_level: float = 0.1
    identification_rms: Optional[Sequence[float]] = None
    f_corner: float = 0.0
    nfft: int = 0
    rcond: float = 1e-3
    lead_s: Optional[float] = None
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
        _check("identification_s", _finite(self.identification_s) and self.identification_s >= 0,
               self.identification_s)
        _check("identification_level", _finite(self.identification_level) and 0 < self.identification_level <= 1,
               self.identification_level)
        if self.identification_rms is not None:
            rms = np.asarray(self.identification_rms, dtype=np.float64).ravel()
            _check("identification_rms", rms.size > 0 and bool(np.all(np.isfinite(rms) & (rms > 0))),
                   self.identification_rms)
        _check("f_corner", _finite(self.f_corner) and self.f_corner >= 0, self.f_corner)
        _check("nfft", isinstance(self.nfft, (int, np.integer)) and not isinstance(self.nfft, bool)
               and (self.nfft == 0 or self.nfft >= 16), self.nfft)
        _check("rcond", _finite(self.rcond) and 0 < self.rcond < 1, self.rcond)
        _check("lead_s", self.lead_s is None or (_finite(self.lead_s) and self.lead_s >= 0), self.lead_s)
        _check("seed", isinstance(self.seed, (int, np.integer)) and 0 <= self.seed < 2**63, self.seed)

    def scales(self, sample_rate: float) -> CampaignScales:
        """The lengths and frequencies of this campaign on a rig at ``sample_rate`` (:mod:`.scales`)."""
        return campaign_scales(self, sample_rate)

    @property
    def updates_impedance(self) -> bool:
        """Whether the impedance changes after it is built from the identification (QNILC with
        Broyden's update, eq 19); otherwise it is :func:`~.identify.campaign_impedance` of the
        estimate throughout, and a checkpoint need not store it."""
        return self.method == "qnilc" and bool(self.qnilc.model.broyden)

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
            v["qnilc"] = QnilcOptions.from_dict(v["qnilc"])
        if "band" in v:
            v["band"] = tuple(v["band"])
        return cls(**v)
