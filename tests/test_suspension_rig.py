"""Tests of the physically based emulated rig (rig_sim.core.suspension), all fast (seconds).

The kernel itself (the twin against the C code, block-wise simulation, the layout) is tested in
test_rig_kernel.py."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from rig_sim.core.base import InterlockTrip, RigModel
from rig_sim.core.registry import make_rig
from rig_sim.core.suspension import SuspensionParams, SuspensionRig

FS = 256.0


def band_limited(n: int, rng: np.random.Generator, f_hi: float = 20.0, f_lo: float = 0.3) -> np.ndarray:
    """Unit-RMS band-limited noise (n x 3) that starts and ends at zero (raised-cosine ramps)."""
    sos = signal.butter(4, [f_lo, f_hi], btype="band", fs=FS, output="sos")
    x = signal.sosfilt(sos, rng.standard_normal((n + 512, 3)), axis=0)[512:]
    ramp = min(int(FS * 0.5), n // 4)
    w = np.ones(n)
    w[:ramp] = 0.5 - 0.5 * np.cos(np.pi * np.arange(ramp) / ramp)
    w[-ramp:] = w[:ramp][::-1]
    x *= w[:, None]
    return x / x.std(axis=0)


@pytest.fixture(scope="module")
def rig() -> SuspensionRig:
    return SuspensionRig(noise_pct=0.0)


def test_interface_and_channels(rig):
    assert isinstance(rig, RigModel)
    assert rig.sample_rate == 256.0
    assert rig.drive_channels == ["Fx_cmd", "Fy_cmd", "Z_cmd"]
    assert rig.drive_units == ["N", "N", "mm"]
    assert rig.response_channels == ["Fx_long", "Fy_lat", "Fz_vert"]
    assert rig.response_units == ["N", "N", "N"]
    assert not set(rig.drive_channels) & set(rig.response_channels)
    assert rig.controller_rate / rig.sample_rate == rig.upsample == 8
    assert isinstance(make_rig("suspension"), SuspensionRig)
    assert isinstance(make_rig("McPherson", noise_pct=0.0), SuspensionRig)
    with pytest.raises(ValueError, match="unknown rig"):
        make_rig("nope")
    with pytest.raises(ValueError, match="integer multiple"):
        SuspensionRig(controller_rate=1000.0)


def test_zero_drive_gives_zero_mean_response():
    rig = SuspensionRig(noise_pct=0.01, seed=3)
    y = rig.play(np.zeros((int(4 * FS), 3)))
    sigma = 0.01 / 100 * rig.transducer_full_scale
    # preload removed: the mean is zero within the noise's standard error
    assert np.all(np.abs(y.mean(axis=0)) < 5 * sigma / np.sqrt(y.shape[0]))
    assert np.allclose(y.std(axis=0), sigma, rtol=0.1)
    quiet = SuspensionRig(noise_pct=0.0).play(np.zeros((512, 3)))
    assert np.max(np.abs(quiet)) < 1e-6


def test_stable_for_random_drives_up_to_the_limits(rig):
    rng = np.random.default_rng(7)
    n = int(6 * FS)
    limits = rig.drive_limits
    # the actuators cannot push harder than supply pressure times area, plus the masses' inertia
    p = rig.params
    bound = 3.0 * p.supply_pressure * max(p.piston_area)
    for trial in range(4):
        d = band_limited(n, rng, f_hi=(5.0, 15.0, 30.0, 50.0)[trial])
        d *= limits / np.max(np.abs(d), axis=0)        # peaks exactly at the drive limits
        d = np.clip(d, -limits, limits)
        y = rig.start_playout(d, response_limits=False).run()   # response limits bypassed on purpose
        assert y.shape == (n, 3)
        assert np.all(np.isfinite(y))
        assert np.max(np.abs(y)) < bound
        try:                                            # through play(): finite or an interlock
            out = rig.play(d)
            assert np.all(np.isfinite(out))
        except InterlockTrip as trip:
            assert trip.channel in rig.drive_channels + rig.response_channels
            assert np.all(np.isfinite(trip.partial_response))


def test_linearised_model_matches_small_signal_response(rig):
    rng = np.random.default_rng(11)
    d = band_limited(int(8 * FS), rng, f_hi=40.0) * np.array([2.0, 2.0, 0.002])   # N, N, mm
    y_lin = rig.linear_response(d)
    y_sim = rig.play(d)
    rel = np.std(y_sim - y_lin, axis=0) / np.std(y_lin, axis=0)
    assert np.all(rel < 0.01), rel
    # and the FRF of the linearised model is that of the simulated small-signal response
    f = np.fft.rfftfreq(d.shape[0], 1 / FS)
    G = rig.small_signal_frf(f[1:])
    assert G.shape == (f.size - 1, 3, 3)
    # response to a single drive channel at a single line (periodic input): compare the line
    n = int(8 * FS)
    k = int(np.argmin(np.abs(f - 7.0)))
    t = np.arange(3 * n) / FS
    for a, amp in enumerate((2.0, 2.0, 0.002)):
        drive = np.zeros((3 * n, 3))
        drive[:, a] = amp * np.sin(2 * np.pi * f[k] * t) * np.clip(t / 2.0, 0, 1)
        y = rig.play(drive)[-n:]                        # steady state: the last period block
        Y = np.fft.rfft(y, axis=0)[k] / (n / 2)
        U = np.fft.rfft(drive[-n:, a])[k] / (n / 2)
        assert np.allclose(Y / U, G[k - 1, :, a], rtol=0.02, atol=0.02 * np.abs(G[k - 1, :, a]).max())


def test_noise_is_seedable_and_reproducible():
    d = band_limited(1024, np.random.default_rng(0)) * np.array([500.0, 500.0, 3.0])
    a = SuspensionRig(noise_pct=0.05, seed=42).play(d)
    b = SuspensionRig(noise_pct=0.05, seed=42).play(d)
    c = SuspensionRig(noise_pct=0.05, seed=43).play(d)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    quiet = SuspensionRig(noise_pct=0.0).play(d)
    sigma = 0.05 / 100 * 25e3
    assert np.allclose((a - quiet).std(axis=0), sigma, rtol=0.15)
    # every playout on one rig draws fresh noise, as on a real rig, but the sequence is seeded
    r1, r2 = SuspensionRig(noise_pct=0.05, seed=5), SuspensionRig(noise_pct=0.05, seed=5)
    first, second = r1.play(d), r1.play(d)
    assert not np.array_equal(first, second)
    assert np.array_equal(first, r2.play(d)) and np.array_equal(second, r2.play(d))


def test_response_limit_trips_interlock_with_channel_name():
    rig = SuspensionRig(noise_pct=0.0, response_limits=(20e3, 20e3, 1500.0))
    t = np.arange(int(3 * FS)) / FS
    d = np.zeros((t.size, 3))
    d[:, 2] = 40.0 * np.sin(2 * np.pi * 1.0 * t) * np.clip(t, 0, 1)    # 40 mm -> Fz >> 1.5 kN
    with pytest.raises(InterlockTrip) as exc:
        rig.play(d)
    trip = exc.value
    assert trip.channel == "Fz_vert"
    assert "Fz_vert" in str(trip)
    assert 0 < trip.samples_played < t.size
    assert trip.partial_response.shape == (trip.samples_played, 3)
    # a drive above its limit trips on the drive channel before anything is played
    d2 = np.zeros((64, 3))
    d2[10, 0] = 1.5 * rig.drive_limits[0]
    with pytest.raises(InterlockTrip) as exc2:
        rig.play(d2)
    assert exc2.value.channel == "Fx_cmd"


def test_stroke_interlock():
    p = SuspensionParams(stroke=(0.075, 0.075, 0.02))
    rig = SuspensionRig(noise_pct=0.0, params=p)
    t = np.arange(int(2 * FS)) / FS
    d = np.zeros((t.size, 3))
    d[:, 2] = 30.0 * np.clip(t, 0, 1)
    with pytest.raises(InterlockTrip) as exc:
        rig.play(d)
    assert exc.value.channel == "Z_cmd"
    assert "stroke" in exc.value.reason


def test_top_mount_lags_the_damper_force():
    """The strut force passes the top mount (Maxwell element): at a high frequency the vertical
    small-signal force lags more than with a rigid top mount, at a low frequency it is the same."""
    soft = SuspensionRig(noise_pct=0.0)
    rigid = SuspensionRig(noise_pct=0.0, params={"top_mount_rate": 0.0})
    f = np.array([2.0, 40.0])
    gs, gr = soft.small_signal_frf(f)[:, 2, 2], rigid.small_signal_frf(f)[:, 2, 2]
    assert abs(gs[0] / gr[0] - 1) < 0.05
    assert abs(gs[1] / gr[1] - 1) > 0.1


def test_little_response_outside_the_data_band():
    """Road-level drive: the nonlinear harmonics the ILC cannot correct (above 50 Hz) and the
    noise stay well below the 1 % tolerance (no irreducible floor)."""
    rig = SuspensionRig(noise_pct=0.01, seed=1)
    n = int(16 * FS)
    d = band_limited(n, np.random.default_rng(5), f_hi=10.0) * np.array([900.0, 900.0, 12.0])
    y = rig.play(d)
    f = np.fft.rfftfreq(n, 1 / FS)
    Y = np.abs(np.fft.rfft(y, axis=0)) ** 2
    frac = np.sqrt(Y[f > 50.0].sum(axis=0) / Y.sum(axis=0))
    assert np.all(frac < 0.005), frac


def test_nonlinearity_is_real():
    """Level dependence from the physics: the response to 100 % of a drive is not 10x the
    response to 10 % (damper, bump-stop, valve, bushings), and the damper is asymmetric."""
    rig = SuspensionRig(noise_pct=0.0)
    d = band_limited(int(6 * FS), np.random.default_rng(4), f_hi=15.0) * np.array([1500.0, 1500.0, 20.0])
    y1 = rig.play(0.1 * d)
    y2 = rig.play(d)
    dev = np.std(y2 - 10 * y1, axis=0) / np.std(y2, axis=0)
    assert dev[2] > 0.05
    t = np.arange(int(3 * FS)) / FS
    z = np.zeros((t.size, 3))
    z[:, 2] = 15.0 * np.sin(2 * np.pi * 3.0 * t) * np.clip(t, 0, 1)
    up, down = rig.play(z)[-256:, 2], rig.play(-z)[-256:, 2]
    assert abs(up.max() + down.min()) > 0.05 * up.max()    # not an odd function of the drive


def test_default_rig_response_is_pinned():
    """The default rig (seed 0) answers the default target as a drive (Z = Fz / 60 N/mm) with
    the figures recorded before the package was restructured: the project's convergence
    figures (QNILC 5 iterations, classical 0.5 nine) rest on these responses."""
    from ilc_drivefile.core.targets import default_target
    t = default_target().data
    drive = np.column_stack([t[:, 0], t[:, 1], t[:, 2] / 60.0])
    y = make_rig("suspension", seed=0).play(drive)
    np.testing.assert_allclose(np.sqrt((y ** 2).mean(axis=0)),
                               [957.9818268073627, 942.483361338823, 2162.1432307890714], rtol=1e-9)
    np.testing.assert_allclose(y[[100, 2000, 5000]],
                               [[-9.380685305210534, 109.27719433180626, -3.8221381824197076],
                                [-12.21064784825608, -16.854331253949702, 122.4513884443645],
                                [-273.748224264566, 324.7517075593013, 611.9291637908569]], rtol=1e-9)


def test_stroke_trip_comes_before_a_later_response_trip():
    """Interlocks trip on whichever limit is reached first in time (a real controller does)."""
    p = SuspensionParams(stroke=(0.075, 0.075, 0.02))
    t = np.arange(int(2 * FS)) / FS
    d = np.zeros((t.size, 3))
    d[:, 2] = 30.0 * np.clip(t, 0, 1)                  # through the 20 mm stroke at ~0.67 s
    stroke_only = SuspensionRig(noise_pct=0.0, params=p)
    with pytest.raises(InterlockTrip) as first:
        stroke_only.play(d)
    k = first.value.samples_played
    assert first.value.channel == "Z_cmd" and 0 < k < t.size
    assert first.value.partial_response.shape == (k, 3)
    # a response limit that the same drive reaches earlier trips first, on the response channel
    fz = np.abs(first.value.partial_response[:, 2])
    early = SuspensionRig(noise_pct=0.0, params=p, response_limits=(20e3, 20e3, 0.5 * fz.max()))
    with pytest.raises(InterlockTrip) as second:
        early.play(d)
    assert second.value.channel == "Fz_vert" and second.value.samples_played < k
