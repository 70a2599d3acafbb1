"""Physical model of the embedded default target: ISO 8608 road, quarter-car front corner, manoeuvres.

Used by ``scripts/make_default_target`` to build ``ilc_drivefile/data/default_target.rsp``, and
by ``tests/test_default_target.py``; it is not part of the runtime package (which only loads the
shipped file, :func:`ilc_drivefile.core.targets.default_target`).  ``docs/default_target.md``
describes the model.  Import it with ``scripts/`` on ``sys.path``; it imports
``ilc_drivefile`` (put ``ros2_ws/src/ilc_drivefile`` on the path first when not installed).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import signal

from ilc_drivefile.core.records import TimeHistory
from ilc_drivefile.core.targets import DEFAULT_TARGET_CHANNELS, DEFAULT_TARGET_UNITS

G = 9.81

#: ISO 8608 degree of roughness Gd(n0) at n0 = 0.1 cycle/m, geometric mean of each class [m^3].
ISO8608_GD0 = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6, "E": 4096e-6,
               "F": 16384e-6, "G": 65536e-6, "H": 262144e-6}


@dataclass(frozen=True)
class CornerModel:
    """Front-left corner of a C-segment car (about 1500 kg), the numbers used for the target."""

    vehicle_mass: float = 1500.0         # kg
    front_share: float = 0.58            # static load on the front axle
    cg_height: float = 0.55              # m
    wheelbase: float = 2.65              # m
    track: float = 1.55                  # m
    front_roll_share: float = 0.6        # share of lateral load transfer taken by the front axle
    front_brake_share: float = 0.7       # share of braking force on the front axle (FWD car)
    sprung_mass: float = 370.0           # kg, sprung mass carried by this corner
    unsprung_mass: float = 42.0          # kg (wheel, hub, brake, half the links)
    wheel_mass: float = 22.0             # kg outboard of the spindle force transducer
    spring_rate: float = 30e3            # N/m at the wheel
    damping: float = 2.6e3               # N s/m at the wheel
    tyre_rate: float = 250e3             # N/m radial
    tyre_footprint: float = 0.18         # m, contact length used for enveloping
    relaxation_length: float = 0.45      # m, lateral tyre relaxation
    long_mode_hz: float = 14.0           # fore-aft wheel mode on the longitudinal bushings
    long_mode_damping: float = 0.2
    scrub_gain: float = 0.06             # m lateral contact-patch scrub per m of wheel travel
    tyre_lateral_rate: float = 160e3     # N/m lateral carcass stiffness


def iso8608_profile(length: float, dx: float, road_class: str, rng: np.random.Generator,
                    n_min: float = 0.011, n_max: float = 10.0) -> np.ndarray:
    """Road elevation [m] on a grid of step ``dx`` over ``length`` metres.

    One-sided displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-2``, ``n0 = 0.1`` cycle/m, between
    ``n_min`` and ``n_max`` cycle/m, built as a sum of harmonics with random phases (inverse FFT).

    Parameters
    ----------
    length, dx : float
        Profile length and grid step [m].
    road_class : str
        ISO 8608 class ``A`` .. ``H`` (:data:`ISO8608_GD0`).
    rng : numpy.random.Generator
        Source of the random phases.
    n_min, n_max : float
        Band of spatial frequencies [cycle/m].

    Returns
    -------
    numpy.ndarray
        ``int(length / dx) + 1`` heights [m].
    """
    m = int(2 ** np.ceil(np.log2(length / dx)))
    n = np.fft.rfftfreq(m, dx)
    dn = n[1] - n[0]
    gd = np.zeros_like(n)
    band = (n >= n_min) & (n <= n_max)
    gd[band] = ISO8608_GD0[road_class] * (n[band] / 0.1) ** -2.0
    amp = np.sqrt(2.0 * gd * dn)
    phase = rng.uniform(0.0, 2.0 * np.pi, n.size)
    spectrum = amp * np.exp(1j * phase) * (m / 2.0)
    return np.fft.irfft(spectrum, m)[: int(length / dx) + 1]


def _smooth_step(t: np.ndarray, t0: float, rise: float) -> np.ndarray:
    """0 before ``t0``, 1 after ``t0 + rise``, raised cosine between."""
    x = np.clip((t - t0) / rise, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _pulse(t: np.ndarray, t0: float, t1: float, rise: float) -> np.ndarray:
    """Smooth plateau of height 1 from ``t0`` to ``t1`` with raised-cosine edges of ``rise`` s."""
    return _smooth_step(t, t0, rise) * (1.0 - _smooth_step(t, t1 - rise, rise))


def manoeuvre(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Longitudinal and lateral vehicle acceleration [m/s^2] of the drive (ISO axes, y left).

    Braking at 0.5 g (2.0-3.8 s), accelerating at 0.3 g (5.0-7.4 s), a double lane change
    (8.5-12.5 s, peaks about 0.5 g), then an S-bend: right at 0.4 g (13.5-16.0 s) and left at
    0.4 g (16.3-18.8 s).  Edges are raised cosines (0.35-0.6 s), so the content is below 3 Hz.

    Parameters
    ----------
    t : numpy.ndarray
        Time [s].

    Returns
    -------
    tuple of numpy.ndarray
        ``(ax, ay)`` [m/s^2].
    """
    ax = -0.5 * G * _pulse(t, 2.0, 3.8, 0.35) + 0.3 * G * _pulse(t, 5.0, 7.4, 0.5)
    ay = np.zeros_like(t)
    lane = (t >= 8.5) & (t <= 12.5)
    tau = (t[lane] - 8.5) / 4.0
    ay[lane] = 0.75 * G * np.sin(2 * np.pi * tau) * np.sin(np.pi * tau) ** 2
    ay += -0.4 * G * _pulse(t, 13.5, 16.0, 0.6) + 0.4 * G * _pulse(t, 16.3, 18.8, 0.6)
    return ax, ay


def _road(x: np.ndarray, t: np.ndarray, road_class: str, rng: np.random.Generator, mdl: CornerModel,
          obstacles: tuple[tuple[float, float, float], ...]) -> tuple[np.ndarray, np.ndarray]:
    """Road height and slope under the wheel at travelled distance ``x``, enveloped by the tyre."""
    dx = 0.01
    road = iso8608_profile(x[-1] + 2.0, dx, road_class, rng)
    grid = np.arange(road.size) * dx
    for t_hit, height, length in obstacles:
        s0 = float(np.interp(t_hit, t, x))
        edge = 0.1
        road += height * _pulse(grid, s0, s0 + length, edge)
    k = max(1, int(round(mdl.tyre_footprint / dx)))
    road = np.convolve(road, np.ones(k) / k, mode="same")       # tyre enveloping
    slope = np.gradient(road, dx)
    return np.interp(x, grid, road), np.interp(x, grid, slope)


def _quarter_car(zr: np.ndarray, fs: float, mdl: CornerModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quarter car, states [zs, vs, zu, vu], input zr: dynamic tyre force, wheel acceleration, travel."""
    ms, mu, ks, cs, kt = mdl.sprung_mass, mdl.unsprung_mass, mdl.spring_rate, mdl.damping, mdl.tyre_rate
    a = np.array([[0, 1, 0, 0],
                  [-ks / ms, -cs / ms, ks / ms, cs / ms],
                  [0, 0, 0, 1],
                  [ks / mu, cs / mu, -(ks + kt) / mu, -cs / mu]])
    b = np.array([[0], [0], [0], [kt / mu]])
    c = np.array([[0, 0, -kt, 0],                               # tyre force (compression +)
                  [ks / mu, cs / mu, -(ks + kt) / mu, -cs / mu],  # wheel acceleration
                  [-1, 0, 1, 0]])                               # wheel travel (bump +)
    d = np.array([[kt], [kt / mu], [0]])
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), 1.0 / fs, method="bilinear")
    y = signal.dlsim((ad, bd, cd, dd, 1.0 / fs), zr - zr[0])[1]
    return y[:, 0], y[:, 1], y[:, 2]


def _relaxation_lag(fy_ss: np.ndarray, v: np.ndarray, fs: float, mdl: CornerModel) -> np.ndarray:
    """First-order lag of the side force, time constant sigma / v."""
    fy = np.empty_like(fy_ss)
    state = 0.0
    for i in range(fy.size):
        alpha = (v[i] / mdl.relaxation_length) / fs
        state += min(alpha, 1.0) * (fy_ss[i] - state)
        fy[i] = state
    return fy


def _longitudinal(ax: np.ndarray, fz_total: np.ndarray, sr: np.ndarray, fs: float, mdl: CornerModel) -> np.ndarray:
    """Braking/traction share (constant brake/drive torque) plus the contact force on the road
    slope, both through the wheel's fore-aft mode."""
    fx_drive = np.where(ax < 0, mdl.front_brake_share, 1.0) * mdl.vehicle_mass * ax / 2.0
    wn = 2 * np.pi * mdl.long_mode_hz
    lon = signal.cont2discrete(([wn ** 2], [1, 2 * mdl.long_mode_damping * wn, wn ** 2]), 1.0 / fs,
                               method="bilinear")
    return signal.lfilter(lon[0].ravel(), lon[1], fx_drive - fz_total * sr)


def _condition(raw: np.ndarray, fs: float, oversample: int, cutoff_hz: float, n_out: int, taper: float,
               sample_rate: float) -> np.ndarray:
    """Zero-phase low pass, decimation, mean removed, cosine tapers to exactly 0 at both ends."""
    sos = signal.butter(6, cutoff_hz, fs=fs, output="sos")
    low = signal.sosfiltfilt(sos, raw, axis=0)[::oversample]
    w = np.ones(n_out)
    nt = int(round(taper * sample_rate))
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(nt) / nt)
    w[:nt] = ramp
    w[n_out - nt:] = ramp[::-1]
    w[-1] = 0.0
    offset = (w[:, None] * low).sum(axis=0) / w.sum()
    data = w[:, None] * (low - offset)                          # zero mean, exactly 0 at both ends
    data[w == 0.0] = 0.0                                        # +0.0, not -0.0
    return data


def synthesize_road_target(seed: int = 8608, duration: float = 21.0, sample_rate: float = 256.0,
                           road_class: str = "D", speed_kmh: float = 70.0,
                           model: CornerModel = CornerModel(), taper: float = 1.0,
                           cutoff_hz: float = 40.0, oversample: int = 8,
                           obstacles: tuple[tuple[float, float, float], ...] = (),
                           accel: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] = manoeuvre,
                           units: str = "N") -> TimeHistory:
    """Spindle forces of the front-left wheel (dynamic part, preload removed), see the docs.

    Vertical: quarter-car (sprung/unsprung mass, spring, damper, radial tyre with footprint
    enveloping) on an ISO 8608 road sampled along the travelled distance, plus quasi-static load
    transfer from the manoeuvre; the spindle force is the tyre force less the wheel's inertia.
    Longitudinal: braking/traction share of this wheel, plus the horizontal component of the
    contact force on the road slope through the wheel's fore-aft mode.  Lateral: this wheel's
    share of the front axle's side force (proportional to its momentary vertical load) through
    the tyre's relaxation lag, plus bump scrub.  The result is low-passed at ``cutoff_hz``,
    decimated to ``sample_rate``, its mean removed and cosine-tapered over ``taper`` seconds at
    both ends, so it starts and ends at exactly 0.

    Parameters
    ----------
    seed : int
        Seed of the road profile's random phases.
    duration, sample_rate : float
        Length [s] and rate [Hz] of the result.
    road_class : str
        ISO 8608 class ``A`` .. ``H``.
    speed_kmh : float
        Speed at the start [km/h].
    model : CornerModel
        The vehicle corner.
    taper : float
        Cosine ramp at each end [s].
    cutoff_hz : float
        Low-pass corner before decimation [Hz].
    oversample : int
        Simulation rate / ``sample_rate``.
    obstacles : tuple of (time_s, height_m, length_m)
        Discrete road features placed where the wheel is at that time: a negative height is a
        pothole, a positive one a bump (flat top, 0.1 m raised-cosine edges).
    accel, units : callable, str
        ``t -> (ax, ay)`` [m/s^2] (default :func:`manoeuvre`); ``N`` (default) or ``kN``.

    Returns
    -------
    TimeHistory
        Channels ``Fx_long``, ``Fy_lat``, ``Fz_vert`` [N].
    """
    mdl = model
    rng = np.random.default_rng(seed)
    fs = sample_rate * oversample
    n_out = int(round(duration * sample_rate))
    t = np.arange(n_out * oversample) / fs
    ax, ay = accel(t)
    v = speed_kmh / 3.6 + np.cumsum(ax) / fs
    x = np.concatenate(([0.0], np.cumsum(v[:-1]) / fs))
    zr, sr = _road(x, t, road_class, rng, mdl, obstacles)
    tyre_dyn, wheel_acc, travel = _quarter_car(zr, fs, mdl)

    m = mdl.vehicle_mass
    static = m * G * mdl.front_share / 2.0
    dfz_long = -m * ax * mdl.cg_height / mdl.wheelbase / 2.0
    dfz_lat = -mdl.front_roll_share * m * ay * mdl.cg_height / mdl.track   # left wheel, ay > 0 to the left
    fz_quasi = static + dfz_long + dfz_lat
    fz_total = fz_quasi + tyre_dyn
    fz_total = np.maximum(fz_total, 0.0)                        # the wheel may not pull on the road
    fz_spindle = fz_total - mdl.wheel_mass * wheel_acc

    fx = _longitudinal(ax, fz_total, sr, fs, mdl)

    # Lateral: wheel's share of the axle side force, relaxation lag sigma / v, plus bump scrub.
    fz_right = np.maximum(static + dfz_long - dfz_lat, 1.0)     # right wheel (road input ignored)
    fy_axle = m * mdl.front_share * ay
    fy = _relaxation_lag(fy_axle * fz_total / (fz_total + fz_right), v, fs, mdl)
    fy += mdl.tyre_lateral_rate * mdl.scrub_gain * travel

    raw = np.column_stack([fx, fy, fz_spindle - static])        # dynamic parts: preload removed
    data = _condition(raw, fs, oversample, cutoff_hz, n_out, taper, sample_rate)
    return _history(data, sample_rate, units, f"synthesize_road_target(seed={seed})")


def _history(data: np.ndarray, sample_rate: float, units: str, source: str) -> TimeHistory:
    """The spindle forces [N] as a time history in ``units`` (``N`` or ``kN``)."""
    if units == "N":
        return TimeHistory(data=data, sample_rate=sample_rate, channel_names=DEFAULT_TARGET_CHANNELS,
                           units=DEFAULT_TARGET_UNITS, source=source)
    return TimeHistory(data=data * {"kN": 1e-3}[units], sample_rate=sample_rate, channel_names=DEFAULT_TARGET_CHANNELS,
                       units=(units,) * len(DEFAULT_TARGET_CHANNELS), source=source)
