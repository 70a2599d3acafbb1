"""The embedded 12-channel full-vehicle target: content, statistics, the physics it claims
(two wheel tracks, the rear on the front's road a wheelbase later, load transfer the body can
carry), reproducibility, and that iterate picks it for the full vehicle."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from ilc_drivefile.core.targets import (DEFAULT_TARGET_CHANNELS, FULL_VEHICLE_TARGET_CHANNELS, default_target_for,
                                        full_vehicle_target)
from rig_sim.core.vehicle_params import VehicleParams

REPO = Path(__file__).resolve().parents[1]
if str(REPO / "scripts") not in sys.path:
    sys.path.insert(0, str(REPO / "scripts"))

from vehicle_target import VehicleModel, synthesize_vehicle_target, two_track_profiles  # noqa: E402

PKG = REPO / "ros2_ws" / "src" / "ilc_drivefile"


@pytest.fixture(scope="module")
def target():
    return full_vehicle_target()


def lowpass(x: np.ndarray, hz: float, fs: float = 256.0) -> np.ndarray:
    return signal.sosfiltfilt(signal.butter(4, hz, fs=fs, output="sos"), x, axis=0)


def test_shape_names_units_rate_and_the_choice_by_channels(target):
    assert target.channel_names == FULL_VEHICLE_TARGET_CHANNELS
    assert target.channel_names[:3] == ("FL_Fx_long", "FL_Fy_lat", "FL_Fz_vert") and len(target.channel_names) == 12
    assert target.units == ("N",) * 12 and target.sample_rate == 256.0 and target.num_samples == 21 * 256
    assert default_target_for(reversed(FULL_VEHICLE_TARGET_CHANNELS)).channel_names == FULL_VEHICLE_TARGET_CHANNELS
    assert default_target_for(["Fx_long", "Fy_lat", "Fz_vert"]).channel_names == DEFAULT_TARGET_CHANNELS
    assert default_target_for().channel_names == DEFAULT_TARGET_CHANNELS


def test_statistics_zero_ends_and_band(target):
    d = target.data
    assert np.all(d[0] == 0.0) and np.all(d[-1] == 0.0) and np.all(np.abs(d.mean(axis=0)) < 1.0)
    rms = d.std(axis=0).reshape(4, 3)                          # wheel x (Fx, Fy, Fz)
    assert np.all((rms[:2, 2] > 1200) & (rms[:2, 2] < 1600))   # front vertical as the corner target's
    assert np.all((rms[2:, 2] > 900) & (rms[2:, 2] < rms[:2, 2].min()))   # rear: lighter axle
    assert np.all(rms[2:, 0] < 0.7 * rms[:2, 0])               # rear braking share 30 %, traction 40 %
    assert np.all(rms[:, 1] > 500)
    f, p = signal.welch(d, fs=256.0, nperseg=1024, axis=0)
    assert np.all(p[f < 15].sum(axis=0) / p.sum(axis=0) > 0.75) and np.all(p[f > 50].sum(axis=0) / p.sum(axis=0) < 1e-4)


def test_the_rear_wheels_see_the_front_road_a_wheelbase_later(target):
    """Cross-correlation of front and rear vertical force (road band) peaks at L / v."""
    fs = target.sample_rate
    band = signal.butter(4, [6.0, 20.0], btype="band", fs=fs, output="sos")
    lo, hi = int(8.5 * fs), int(12.5 * fs)                     # lane change: about 65 km/h
    front = signal.sosfiltfilt(band, target.data[:, 2])[lo:hi]
    rear = signal.sosfiltfilt(band, target.data[:, 8])[lo:hi]
    lags = np.arange(0, int(0.3 * fs))
    xc = [np.dot(front[:front.size - k], rear[k:]) for k in lags]
    delay = lags[int(np.argmax(xc))] / fs
    assert 2.65 / (70 / 3.6) < delay < 2.65 / (60 / 3.6)       # 0.136-0.159 s


def test_left_and_right_tracks_are_coherent_for_long_waves_only():
    left, right = two_track_profiles(6000.0, 0.05, "D", np.random.default_rng(1), 0.15, n_min=0.011)
    f, coh = signal.coherence(left, right, fs=20.0, nperseg=4096)
    assert np.median(coh[(f > 0.015) & (f < 0.03)]) > 0.7     # waves of 30-70 m: common to both tracks
    assert np.median(coh[(f > 1.0) & (f < 3.0)]) < 0.05       # waves shorter than 1 m: independent
    assert np.var(left) == pytest.approx(np.var(right), rel=0.1)


def test_load_transfer_is_one_the_rigs_body_can_carry(target):
    """Below 0.5 Hz the four vertical forces sum to ~0 and their pitch and roll moments about the
    CG balance those of the horizontal forces at the ground (h below the CG), as on the rig."""
    m = VehicleModel()
    x, y = m.corner_points()
    d = lowpass(target.data, 0.5)
    fx, fy, fz = d[:, 0::3], d[:, 1::3], d[:, 2::3]
    pitch = (fz * x).sum(axis=1)
    roll = (fz * y).sum(axis=1)
    assert np.std(fz.sum(axis=1)) < 0.05 * np.std(fz[:, 0]) * 4
    assert np.std(pitch + m.cg_height * fx.sum(axis=1)) < 0.05 * np.std(pitch)
    assert np.std(roll + m.cg_height * fy.sum(axis=1)) < 0.05 * np.std(roll)


def test_the_targets_car_has_the_rigs_geometry():
    m, v = VehicleModel(), VehicleParams()
    assert (m.wheelbase, m.track_front, m.track_rear, m.cg_height) == (v.wheelbase, v.track_front, v.track_rear,
                                                                      v.cg_height)
    assert (m.sprung_mass, m.roll_inertia, m.pitch_inertia) == (v.sprung_mass, v.roll_inertia, v.pitch_inertia)
    assert v.restraint_height - v.wheel_centre_height == pytest.approx(v.cg_height)
    assert m.wheelbase * (1 - m.front_share) == pytest.approx(v.cg_behind_front_axle, abs=0.01)


@pytest.mark.slow
def test_regeneration_matches_the_shipped_file(target):
    fresh = synthesize_vehicle_target()
    np.testing.assert_array_equal(target.data, fresh.data.astype(np.float32))
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "make_default_target"), "--rig", "full_vehicle",
                          "--check"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "full_vehicle_target.rsp: matches a fresh build" in out.stdout


def test_iterate_loads_the_full_vehicle_target_for_the_full_vehicles_channels():
    from ilc_drivefile.parameters import settings_from_values
    from ilc_drivefile.preparation import load_target
    settings = settings_from_values({})
    assert load_target(settings, FULL_VEHICLE_TARGET_CHANNELS).channel_names == FULL_VEHICLE_TARGET_CHANNELS
    assert load_target(settings, ["Fx_long", "Fy_lat", "Fz_vert"]).channel_names == DEFAULT_TARGET_CHANNELS
    assert load_target(settings).channel_names == DEFAULT_TARGET_CHANNELS
