"""The operating envelope: rigs and targets drawn across what a lab changes, not what a rig is.

The zoo and the random corners vary the rig's physics at one setting (256 Hz, 0.25-50 Hz,
limits far away). These cases vary the lab's settings instead: the sample rate, the control
band, the record length, the channel count, the engineering units, drive limits that bind, a
rig that drifts between playouts, linear or nonlinear. Each rig is N closed loops with cross
terms, the same structure at every rate (every frequency a multiple of the band's upper edge):

    x_m = D_m(u_m) + sum_a C[m, a] H(u_a),     y_m = s_y (x_m + nonlinearity(x_m)) (1 + d)^j + noise

with D_m a second-order closed loop (unity static gain, natural frequency ``loop_ratio`` x the
band's upper edge, damping ``loop_damping``), H one second-order coupling path, C a coupling
matrix with zero diagonal, ``s_y / s_u`` the units, j the playout's number and d the drift per
playout. The nonlinearity (``hardening`` or ``bump``) is a static, level-dependent stiffening
of the loop's output, sized from the target's own level, so a 10 % identification sees the rig
nearly linear and the target level does not. Targets are what the rig itself answers to a
band-limited, road-like drive (reachable by construction); drive limits are set so that they
bind on ``limit_share`` of the samples of that drive.

Every range is fixed in :data:`RANGES` (documented in docs/benchmarks.md) before any figure is
made; ``draw_cases(count, draw)`` draws from them with ``numpy.random.default_rng(draw)``.
Records are samples x channels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.signal import lfilter

from .published import second_order

__all__ = ["RANGES", "EnvelopeCase", "EnvelopeRig", "draw_case", "draw_cases", "LimitCrossed"]

#: the ranges every case is drawn from (uniform, or log-uniform where marked "log")
RANGES: dict[str, tuple] = {
    "sample_rate": (128.0, 4096.0, "log"),         # Hz
    "band_high": (0.08, 0.45, "lin"),              # upper edge, fraction of the sample rate
    "band_low": (0.05, 2.0, "log"),                # lower edge, Hz (at most a fifth of the upper one)
    "seconds": (5.0, 1800.0, "log"),               # target length, s
    "channels": (1, 24, "int"),
    "response_unit": (1e-3, 1e6, "log"),           # response units per model unit (mN .. MN)
    "drive_unit": (1e-3, 1e3, "log"),              # drive units per model unit
    "loop_ratio": (0.5, 1.4, "lin"),               # loop natural frequency / band upper edge
    "loop_damping": (0.35, 0.8, "lin"),
    "coupling": (0.0, 0.25, "lin"),                # sum of |C| per row
    "nonlinear": ("linear", "hardening", "bump"),
    "nonlinear_strength": (0.1, 0.6, "lin"),       # added stiffness at the target's peak level
    "limit_share": (0.0, 0.01, "lin"),             # share of the converged drive's samples beyond a limit
    "limited_channels": (0.2, 1.0, "lin"),         # share of the drive channels that get a binding limit
    "drift": (0.0, 0.03, "lin"),                   # loop gain change per playout
    "noise_pct": (0.005, 0.05, "log"),             # transducer noise, % of the response RMS
}
#: a case's record is at most this many samples x channels (the sweep plays every case ~90 times)
MAX_SAMPLES_X_CHANNELS = 2_000_000


class LimitCrossed(RuntimeError):
    """A drive sample beyond the rig's drive limits was sent (the envelope's interlock)."""


@dataclass(frozen=True)
class EnvelopeCase:
    """One drawn case (see the module docstring); ``make(seed)`` builds its rig."""

    name: str
    sample_rate: float
    band: tuple[float, float]
    seconds: float
    channels: int
    response_unit: float
    drive_unit: float
    loop_ratio: np.ndarray = field(compare=False)
    loop_damping: np.ndarray = field(compare=False)
    coupling: float = 0.0
    nonlinear: str = "linear"
    nonlinear_strength: float = 0.0
    limit_share: float = 0.0
    limited_channels: float = 0.0
    drift: float = 0.0
    noise_pct: float = 0.01
    structure_seed: int = 0

    @property
    def binding(self) -> bool:
        """Whether drive limits bind on the converged drive."""
        return self.limit_share > 0

    def describe(self) -> str:
        lo, hi = self.band
        nl = self.nonlinear if self.nonlinear == "linear" else f"{self.nonlinear} {self.nonlinear_strength:.2f}"
        return (f"fs={self.sample_rate:g} band={lo:.3g}-{hi:.4g} {self.seconds:.0f}s {self.channels}ch "
                f"units={self.response_unit:.3g}/{self.drive_unit:.3g} {nl} limits={100 * self.limit_share:.2f}% "
                f"drift={100 * self.drift:.1f}%")

    def make(self, seed: int = 0, *, limits: bool = True, drift: bool = True) -> "EnvelopeRig":
        """The case's rig (noise seed ``seed``); ``limits``/``drift`` False: without them."""
        return EnvelopeRig(self, seed=seed, limits=limits, drift=drift)

    def target(self) -> np.ndarray:
        """The target: the noise-free, drift-free rig's answer to the case's drive (samples x channels)."""
        return _target_and_drive(self)[0]

    def true_drive(self) -> np.ndarray:
        """The drive that produced the target (the converged drive of a noise-free campaign)."""
        return _target_and_drive(self)[1]


def _uniform(rng: np.random.Generator, key: str) -> float:
    lo, hi, kind = RANGES[key]
    if kind == "log":
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    if kind == "int":
        return float(rng.integers(lo, hi + 1))
    return float(rng.uniform(lo, hi))


def draw_case(rng: np.random.Generator, index: int = 0) -> EnvelopeCase:
    """One case from :data:`RANGES`."""
    fs = _uniform(rng, "sample_rate")
    hi = _uniform(rng, "band_high") * fs
    lo = min(_uniform(rng, "band_low"), hi / 5.0)
    channels = int(_uniform(rng, "channels"))
    seconds = _uniform(rng, "seconds")
    seconds = min(seconds, MAX_SAMPLES_X_CHANNELS / (fs * channels))
    seconds = max(seconds, RANGES["seconds"][0])
    kinds = RANGES["nonlinear"]
    nonlinear = str(kinds[int(rng.integers(0, len(kinds)))])
    binding = rng.uniform() < 0.5                         # half the cases with binding limits
    return EnvelopeCase(
        name=f"env{index}", sample_rate=round(fs, 3), band=(round(lo, 4), round(hi, 3)), seconds=round(seconds, 2),
        channels=channels, response_unit=_uniform(rng, "response_unit"), drive_unit=_uniform(rng, "drive_unit"),
        loop_ratio=rng.uniform(*RANGES["loop_ratio"][:2], channels),
        loop_damping=rng.uniform(*RANGES["loop_damping"][:2], channels),
        coupling=_uniform(rng, "coupling") if channels > 1 else 0.0, nonlinear=nonlinear,
        nonlinear_strength=_uniform(rng, "nonlinear_strength") if nonlinear != "linear" else 0.0,
        limit_share=_uniform(rng, "limit_share") if binding else 0.0,
        limited_channels=_uniform(rng, "limited_channels") if binding else 0.0,
        drift=_uniform(rng, "drift") if rng.uniform() < 0.5 else 0.0, noise_pct=_uniform(rng, "noise_pct"),
        structure_seed=int(rng.integers(0, 2 ** 31)))


def draw_cases(count: int, draw: int = 0) -> list[EnvelopeCase]:
    """``count`` cases from ``numpy.random.default_rng(draw)``: the same draw gives the same cases."""
    rng = np.random.default_rng(draw)
    return [draw_case(rng, i) for i in range(int(count))]


class _Plant:
    """The linear part: loops, coupling path and matrix, in model units."""

    def __init__(self, case: EnvelopeCase) -> None:
        fs, f_hi = case.sample_rate, case.band[1]
        n = case.channels
        self.loops = [second_order(1.0, min(0.45 * fs, float(r) * f_hi), float(z), fs)
                      for r, z in zip(case.loop_ratio, case.loop_damping)]
        self.path = second_order(1.0, min(0.45 * fs, 0.6 * f_hi), 0.4, fs)
        rng = np.random.default_rng(case.structure_seed)
        c = rng.uniform(0.2, 1.0, (n, n)) * rng.choice([-1.0, 1.0], (n, n))
        np.fill_diagonal(c, 0.0)
        rows = np.abs(c).sum(axis=1)
        self.coupling = c * np.where(rows > 0, case.coupling / np.where(rows > 0, rows, 1.0), 0.0)[:, None]

    def linear(self, u: np.ndarray) -> np.ndarray:
        x = np.empty_like(u)
        for m, (b, a) in enumerate(self.loops):
            x[:, m] = lfilter(b, a, u[:, m])
        if np.any(self.coupling):
            x += lfilter(*self.path, u, axis=0) @ self.coupling.T
        return x


def _road_drive(case: EnvelopeCase) -> np.ndarray:
    """A band-limited, road-like drive in model units: pink from the band's lower edge to 0.7 of
    its upper one (unit RMS), with a pothole every 5 s (a burst of up to about 3 RMS on every
    channel), tapered at both ends (then unit RMS per channel)."""
    fs = case.sample_rate
    n = int(round(case.seconds * fs))
    rng = np.random.default_rng(case.structure_seed + 1)
    spec = np.fft.rfft(rng.standard_normal((n, case.channels)), axis=0)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    lo, hi = case.band
    shape = np.where((f >= lo) & (f <= 0.7 * hi), 1.0 / np.sqrt(np.maximum(f, lo) / lo), 0.0)
    u = np.fft.irfft(spec * shape[:, None], n=n, axis=0)
    u /= np.maximum(u.std(axis=0), 1e-300)               # unit RMS before the events: they are a few samples
    events = rng.integers(0, n, size=max(1, int(case.seconds / 5.0)))
    width = max(4, int(fs / (0.3 * hi)))
    t = np.arange(n)
    for e in events:                                     # potholes: short bursts on every channel
        u += 3.0 * np.exp(-0.5 * ((t - e) / width) ** 2)[:, None] * rng.standard_normal(case.channels)[None, :]
    u /= np.maximum(u.std(axis=0), 1e-12)
    ramp = min(n // 4, int(round(fs / max(lo, 0.1))))
    w = np.ones(n)
    w[:ramp] = 0.5 - 0.5 * np.cos(np.pi * np.arange(ramp) / ramp)
    w[n - ramp:] = w[:ramp][::-1]
    return u * w[:, None]


def _target_and_drive(case: EnvelopeCase) -> tuple[np.ndarray, np.ndarray]:
    rig = EnvelopeRig(case, seed=0, limits=False, drift=False, noise=False)
    u = _road_drive(case) * case.drive_unit
    return rig.play(u), u


class EnvelopeRig:
    """The rig of an :class:`EnvelopeCase`: ``sample_rate``, ``play(drive)``, limits and channels."""

    def __init__(self, case: EnvelopeCase, *, seed: int = 0, limits: bool = True, drift: bool = True,
                 noise: bool = True) -> None:
        self.case = case
        self.name = case.name
        self.sample_rate = float(case.sample_rate)
        self.plant = _Plant(case)
        self.rng = np.random.default_rng(seed)
        self.drift = case.drift if drift else 0.0
        self.noise = noise
        self.playouts = 0
        self.worst_excess = 0.0          # largest |u| / limit - 1 over every drive sent (> 0: a limit crossed)
        n = case.channels
        self.drive_channels = [f"u{c + 1}" for c in range(n)]
        self.response_channels = [f"y{c + 1}" for c in range(n)]
        self.x_ref = np.ones(n)
        self.y_rms = np.ones(n)
        if case.nonlinear != "linear" or noise or limits:
            self._size_from_target(limits)
        else:
            self.drive_limits = np.full(n, np.inf)
        self.response_limits = None

    def _size_from_target(self, limits: bool) -> None:
        """The nonlinearity's level, the noise and the drive limits, from the case's own drive."""
        case = self.case
        u = _road_drive(case)
        x = self.plant.linear(u)
        self.x_ref = np.maximum(np.max(np.abs(x), axis=0), 1e-12)
        self.y_rms = np.maximum(x.std(axis=0), 1e-12) * case.response_unit
        peak = np.max(np.abs(u), axis=0) * case.drive_unit
        self.drive_limits = 3.0 * peak
        if limits and case.limit_share > 0:
            k = max(1, int(round(case.limited_channels * case.channels)))
            chosen = np.random.default_rng(case.structure_seed + 2).choice(case.channels, size=k, replace=False)
            for c in chosen:
                self.drive_limits[c] = float(np.quantile(np.abs(u[:, c]), 1.0 - case.limit_share)) * case.drive_unit
        elif not limits:
            self.drive_limits = np.full(case.channels, np.inf)

    def nonlinearity(self, x: np.ndarray) -> np.ndarray:
        """The loop outputs' level-dependent stiffening (model units)."""
        case = self.case
        if case.nonlinear == "hardening":                # + strength at the target's peak
            return x * (1.0 + case.nonlinear_strength * (x / self.x_ref) ** 2)
        if case.nonlinear == "bump":                     # a stop reached at 60 % of the peak level
            gap = 0.6 * self.x_ref
            over = np.maximum(np.abs(x) - gap, 0.0)
            return x + np.sign(x) * over * (case.nonlinear_strength / 0.4)
        return x

    def play(self, drive: np.ndarray, purpose: str = "", iteration: int = -1) -> np.ndarray:
        """The response to ``drive`` (samples x channels); LimitCrossed if a sample is beyond a drive limit."""
        u = np.asarray(drive, dtype=np.float64)
        if np.all(np.isfinite(self.drive_limits)):
            excess = float(np.max(np.abs(u) / self.drive_limits[None, :])) - 1.0
            self.worst_excess = max(self.worst_excess, excess)
            if excess > 0:
                raise LimitCrossed(f"drive limit crossed by {100 * excess:.3g} % ({purpose} {iteration})")
        x = self.plant.linear(u / self.case.drive_unit)
        y = self.nonlinearity(x) * self.case.response_unit * (1.0 + self.drift) ** self.playouts
        self.playouts += 1
        if self.noise:
            y += self.rng.standard_normal(y.shape) * (self.case.noise_pct / 100.0) * self.y_rms[None, :]
        return y
