"""Physical model of the embedded full-vehicle target: two-track ISO 8608 road, 7-DOF car, manoeuvres.

Used by ``scripts/make_default_target --rig full_vehicle`` to build
``ilc_drivefile/data/full_vehicle_target.rsp``, and by ``tests/test_vehicle_target.py``; not
part of the runtime package (:func:`ilc_drivefile.core.targets.full_vehicle_target` loads the
shipped file).  It extends the quarter-car corner of ``road_target.py`` to the four wheels of
the same car on the same drive: left and right wheel tracks with a realistic cross-coherence,
the rear wheels on the front wheels' tracks a wheelbase later, a body with heave, roll and
pitch on four suspensions with anti-roll bars, so that braking and cornering load transfer and
its split between the axles come out of the body's equilibrium.  ``docs/default_target.md``
("The full-vehicle target") describes the model.  Import it with ``scripts/`` on ``sys.path``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from ilc_drivefile.core.records import TimeHistory
from ilc_drivefile.core.targets import FULL_VEHICLE_TARGET_CHANNELS, FULL_VEHICLE_TARGET_UNITS
from road_target import G, ISO8608_GD0, _condition, manoeuvre

#: wheel order of the channels: front left, front right, rear left, rear right
WHEELS = ("FL", "FR", "RL", "RR")


@dataclass(frozen=True)
class VehicleModel:
    """The C-segment car of the corner target (about 1500 kg) with all four wheels.

    The geometry (wheelbase, tracks, CG height) is the full-vehicle rig's
    (``rig_sim.core.vehicle_params.VehicleParams``; a test checks it), so the target's
    quasi-static load transfer is one the rig's body can carry.
    """

    vehicle_mass: float = 1500.0         # kg
    front_share: float = 0.58            # static load on the front axle
    cg_height: float = 0.55              # m
    wheelbase: float = 2.65              # m
    track_front: float = 1.55            # m
    track_rear: float = 1.53             # m
    sprung_mass: float = 1340.0          # kg
    roll_inertia: float = 500.0          # kg m^2, about the CG
    pitch_inertia: float = 2100.0        # kg m^2, about the CG
    front_brake_share: float = 0.7       # braking force on the front axle
    front_drive_share: float = 0.6       # traction force on the front axle (on-demand all-wheel drive)
    spring_front: float = 35e3           # N/m at the wheel (spring, top mount, bushings)
    spring_rear: float = 29e3            # N/m
    arb_front: float = 20e3              # N/m anti-roll bar rate at the wheel (one wheel moved)
    arb_rear: float = 8e3                # N/m
    damping_front: float = 2.6e3         # N s/m at the wheel
    damping_rear: float = 2.0e3          # N s/m
    unsprung_front: float = 42.0         # kg (wheel, hub, brake, half the links)
    unsprung_rear: float = 38.0          # kg
    wheel_mass_front: float = 22.0       # kg outboard of the spindle force transducer
    wheel_mass_rear: float = 21.0        # kg
    tyre_rate: float = 250e3             # N/m radial
    tyre_footprint: float = 0.18         # m, contact length used for enveloping
    relaxation_length: float = 0.45      # m, lateral tyre relaxation
    long_mode_hz: float = 14.0           # fore-aft wheel mode on the longitudinal bushings
    long_mode_damping: float = 0.2
    scrub_front: float = 0.06            # m lateral contact-patch scrub per m of wheel travel (outwards)
    scrub_rear: float = 0.03
    tyre_lateral_rate: float = 160e3     # N/m lateral carcass stiffness
    coherence_wavenumber: float = 0.15   # cycle/m: left/right coherence exp(-n / this)
    longest_wave: float = 20.0           # m: road waves longer than this are left out (see the docs)

    def corner_points(self) -> tuple[np.ndarray, np.ndarray]:
        """x (ahead of the CG) and y (left of it) of the wheels FL, FR, RL, RR [m]."""
        a = self.wheelbase * (1.0 - self.front_share)
        b = self.wheelbase - a
        tf, tr = self.track_front / 2, self.track_rear / 2
        return np.array([a, a, -b, -b]), np.array([tf, -tf, tr, -tr])

    def static_loads(self) -> np.ndarray:
        """Static wheel loads FL, FR, RL, RR [N]."""
        f = self.vehicle_mass * G * self.front_share / 2.0
        r = self.vehicle_mass * G * (1.0 - self.front_share) / 2.0
        return np.array([f, f, r, r])


def two_track_profiles(length: float, dx: float, road_class: str, rng: np.random.Generator, n_c: float,
                       n_min: float = 0.011, n_max: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Left and right wheel-track elevations [m] with the ISO 8608 PSD and coherence exp(-n / n_c).

    Each track has the one-sided PSD ``Gd(n0) (n / n0)^-2`` of :func:`road_target.iso8608_profile`;
    the right track's spectrum is ``rho(n) L(n) + sqrt(1 - rho(n)^2) I(n)`` with ``L`` the left's,
    ``I`` an independent one and ``rho = exp(-n / n_c)``: long waves are common to both tracks
    (coherence -> 1), waves of a few track widths and shorter are independent (coherence -> 0).

    Parameters
    ----------
    length, dx : float
        Profile length and grid step [m].
    road_class : str
        ISO 8608 class ``A`` .. ``H``.
    rng : numpy.random.Generator
        Source of the random phases.
    n_c : float
        Coherence wavenumber [cycle/m].
    n_min, n_max : float
        Band of spatial frequencies [cycle/m].

    Returns
    -------
    tuple of numpy.ndarray
        ``(left, right)``, ``int(length / dx) + 1`` heights each [m].
    """
    m = int(2 ** np.ceil(np.log2(length / dx)))
    n = np.fft.rfftfreq(m, dx)
    gd = np.zeros_like(n)
    band = (n >= n_min) & (n <= n_max)
    gd[band] = ISO8608_GD0[road_class] * (n[band] / 0.1) ** -2.0
    amp = np.sqrt(2.0 * gd * (n[1] - n[0])) * (m / 2.0)
    left = amp * np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, n.size))
    other = amp * np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, n.size))
    rho = np.exp(-n / n_c)
    right = rho * left + np.sqrt(1.0 - rho ** 2) * other
    k = int(length / dx) + 1
    return np.fft.irfft(left, m)[:k], np.fft.irfft(right, m)[:k]


def wheel_roads(x: np.ndarray, road_class: str, rng: np.random.Generator, mdl: VehicleModel
                ) -> tuple[np.ndarray, np.ndarray]:
    """Road height and slope under each wheel (n x 4, FL FR RL RR), enveloped by the tyre.

    The front wheels are at the travelled distance ``x``, the rear wheels a wheelbase behind
    them on the same tracks, so they see the front's road ``wheelbase / v`` later.
    """
    dx = 0.01
    origin = mdl.wheelbase + 1.0
    tracks = two_track_profiles(x[-1] + origin + 2.0, dx, road_class, rng, mdl.coherence_wavenumber,
                                n_min=1.0 / mdl.longest_wave)
    kf = max(1, int(round(mdl.tyre_footprint / dx)))
    grid = np.arange(tracks[0].size) * dx - origin
    heights, slopes = [], []
    for track in tracks:
        env = np.convolve(track, np.ones(kf) / kf, mode="same")     # tyre enveloping
        heights.append(env)
        slopes.append(np.gradient(env, dx))
    zr = np.empty((x.size, 4))
    sr = np.empty((x.size, 4))
    for w, (side, back) in enumerate(((0, 0.0), (1, 0.0), (0, mdl.wheelbase), (1, mdl.wheelbase))):
        zr[:, w] = np.interp(x - back, grid, heights[side])
        sr[:, w] = np.interp(x - back, grid, slopes[side])
    return zr, sr


def _seven_dof(mdl: VehicleModel, fs: float) -> signal.StateSpace:
    """Discrete 7-DOF car: body heave, roll, pitch, four wheels; inputs road heights (4), roll and
    pitch moments (2); outputs dynamic tyre forces (4), wheel accelerations (4), wheel travel (4)."""
    xc, yc = mdl.corner_points()
    Gm = np.column_stack([np.ones(4), yc, -xc])                          # corner z = G [zb, phi, theta]
    ks = np.diag([mdl.spring_front] * 2 + [mdl.spring_rear] * 2)
    ks[:2, :2] += mdl.arb_front * np.array([[1.0, -1.0], [-1.0, 1.0]])
    ks[2:, 2:] += mdl.arb_rear * np.array([[1.0, -1.0], [-1.0, 1.0]])
    cs = np.diag([mdl.damping_front] * 2 + [mdl.damping_rear] * 2)
    kt = mdl.tyre_rate
    mu = np.array([mdl.unsprung_front] * 2 + [mdl.unsprung_rear] * 2)
    M = np.diag(np.concatenate([[mdl.sprung_mass, mdl.roll_inertia, mdl.pitch_inertia], mu]))
    K = np.block([[Gm.T @ ks @ Gm, -Gm.T @ ks], [-ks @ Gm, ks + kt * np.eye(4)]])
    C = np.block([[Gm.T @ cs @ Gm, -Gm.T @ cs], [-cs @ Gm, cs]])
    Bf = np.zeros((7, 6))
    Bf[3:, :4] = kt * np.eye(4)                                         # road through the tyres
    Bf[1, 4] = Bf[2, 5] = 1.0                                           # roll and pitch moments
    Mi = np.linalg.inv(M)
    a = np.block([[np.zeros((7, 7)), np.eye(7)], [-Mi @ K, -Mi @ C]])
    b = np.vstack([np.zeros((7, 6)), Mi @ Bf])
    zu = np.hstack([np.zeros((4, 3)), np.eye(4)])
    travel = np.hstack([zu - np.hstack([Gm, np.zeros((4, 4))]), np.zeros((4, 7))])
    c = np.vstack([np.hstack([-kt * zu, np.zeros((4, 7))]), a[10:14], travel])
    d = np.vstack([np.hstack([kt * np.eye(4), np.zeros((4, 2))]), b[10:14], np.zeros((4, 6))])
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), 1.0 / fs, method="bilinear")
    return signal.StateSpace(ad, bd, cd, dd, dt=1.0 / fs)


def _lag(x: np.ndarray, v: np.ndarray, fs: float, length: float) -> np.ndarray:
    """First-order lag over distance (time constant length / v) of each column of ``x``."""
    alpha = np.minimum(v / length / fs, 1.0)
    out = np.empty_like(x)
    state = np.zeros(x.shape[1])
    for i in range(x.shape[0]):
        state += alpha[i] * (x[i] - state)
        out[i] = state
    return out


def _horizontal_manoeuvre(ax: np.ndarray, ay: np.ndarray, mdl: VehicleModel) -> tuple[np.ndarray, np.ndarray]:
    """Per-wheel braking/traction force (n x 4) and the axles' steady-state side forces (n x 2)."""
    m = mdl.vehicle_mass
    front = np.where(ax < 0, mdl.front_brake_share, mdl.front_drive_share)  # braking 70/30, traction 60/40
    fx = np.column_stack([front, front, 1.0 - front, 1.0 - front]) * (m * ax / 2.0)[:, None]
    fy_axles = np.column_stack([mdl.front_share * m * ay, (1.0 - mdl.front_share) * m * ay])
    return fx, fy_axles


def _spindle_forces(mdl: VehicleModel, fs: float, v: np.ndarray, fx_man: np.ndarray, fy_axles: np.ndarray,
                    fz_total: np.ndarray, slope: np.ndarray, travel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Longitudinal and lateral spindle forces of the four wheels (n x 4 each).

    Longitudinal: the wheel's braking/traction force plus the contact force on the road slope,
    through the fore-aft mode.  Lateral: the axle's side force split by the momentary wheel
    loads, through the tyre's relaxation lag, plus the bump scrub of a rolling tyre (the
    carcass deflection of the outward contact-patch motion relaxes over the relaxation length).
    """
    wn = 2 * np.pi * mdl.long_mode_hz
    lon = signal.cont2discrete(([wn ** 2], [1, 2 * mdl.long_mode_damping * wn, wn ** 2]), 1.0 / fs,
                               method="bilinear")
    fx = signal.lfilter(lon[0].ravel(), lon[1], fx_man - fz_total * slope, axis=0)
    share = np.empty_like(fx)
    for axle, (left, right) in enumerate(((0, 1), (2, 3))):
        total = np.maximum(fz_total[:, left] + fz_total[:, right], 1.0)
        share[:, left] = fy_axles[:, axle] * fz_total[:, left] / total
        share[:, right] = fy_axles[:, axle] * fz_total[:, right] / total
    fy = _lag(share, v, fs, mdl.relaxation_length)
    scrub = np.array([mdl.scrub_front, -mdl.scrub_front, mdl.scrub_rear, -mdl.scrub_rear])
    fy += mdl.tyre_lateral_rate * scrub * (travel - _lag(travel, v, fs, mdl.relaxation_length))
    return fx, fy


def synthesize_vehicle_target(seed: int = 8608, duration: float = 21.0, sample_rate: float = 256.0,
                              road_class: str = "D", speed_kmh: float = 70.0, model: VehicleModel = VehicleModel(),
                              taper: float = 1.0, cutoff_hz: float = 40.0, oversample: int = 8) -> TimeHistory:
    """Spindle forces of the four wheels (dynamic parts, static loads removed), see the docs.

    The drive and manoeuvres are the corner target's (:func:`road_target.manoeuvre`, 70 km/h,
    ISO 8608 class D).  Vertical: the 7-DOF car on the four wheels' roads; the braking and
    traction forces (at the ground, h below the CG) pitch the body and the axles' side forces
    roll it, so load transfer and its front/rear split come from the body's equilibrium on its
    springs and anti-roll bars; the tyre may not pull on the road; the spindle force is the tyre
    force less the inertia outboard of the transducer.  Longitudinal and lateral: see
    :func:`_spindle_forces`.  Conditioned as the corner target (40 Hz zero-phase low pass,
    decimation, mean removed, 1 s cosine tapers).

    Parameters
    ----------
    seed : int
        Seed of the road profiles' random phases.
    duration, sample_rate : float
        Length [s] and rate [Hz] of the result.
    road_class : str
        ISO 8608 class.
    speed_kmh : float
        Speed at the start [km/h].
    model : VehicleModel
        The car.
    taper, cutoff_hz, oversample :
        Conditioning, as :func:`road_target.synthesize_road_target`.

    Returns
    -------
    TimeHistory
        Channels ``FL_Fx_long``, ``FL_Fy_lat``, ``FL_Fz_vert``, ..., ``RR_Fz_vert`` [N].
    """
    mdl = model
    rng = np.random.default_rng(seed)
    fs = sample_rate * oversample
    n_out = int(round(duration * sample_rate))
    t = np.arange(n_out * oversample) / fs
    ax, ay = manoeuvre(t)
    v = speed_kmh / 3.6 + np.cumsum(ax) / fs
    x = np.concatenate(([0.0], np.cumsum(v[:-1]) / fs))
    zr, slope = wheel_roads(x, road_class, rng, mdl)
    fx_man, fy_axles = _horizontal_manoeuvre(ax, ay, mdl)
    h = mdl.cg_height
    moments = np.column_stack([h * _lag(fy_axles, v, fs, mdl.relaxation_length).sum(axis=1),   # roll
                               -h * fx_man.sum(axis=1)])                                       # pitch
    y = signal.dlsim(_seven_dof(mdl, fs), np.hstack([zr - zr[0], moments]))[1]
    tyre_dyn, wheel_acc, travel = y[:, 0:4], y[:, 4:8], y[:, 8:12]
    static = mdl.static_loads()
    fz_total = np.maximum(static + tyre_dyn, 0.0)                   # the wheel may not pull on the road
    wheel_mass = np.array([mdl.wheel_mass_front] * 2 + [mdl.wheel_mass_rear] * 2)
    fz_spindle = fz_total - wheel_mass * wheel_acc
    fx, fy = _spindle_forces(mdl, fs, v, fx_man, fy_axles, fz_total, slope, travel)
    raw = np.column_stack([np.column_stack([fx[:, w], fy[:, w], fz_spindle[:, w] - static[w]]) for w in range(4)])
    data = _condition(raw, fs, oversample, cutoff_hz, n_out, taper, sample_rate)
    return TimeHistory(data=data, sample_rate=sample_rate, channel_names=FULL_VEHICLE_TARGET_CHANNELS,
                       units=FULL_VEHICLE_TARGET_UNITS, source=f"synthesize_vehicle_target(seed={seed})")
