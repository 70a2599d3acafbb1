"""The full-vehicle rig: channels and limits, layout, stability, body coupling, twin == C,
block-wise == one call, interlocks (ROS-free)."""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from rig_sim.core import kernel
from rig_sim.core.base import InterlockTrip
from rig_sim.core.kernel.layout import LAYOUT, VEHICLE_LAYOUT, VEHICLE_SOURCE_NAME, kernel_source, parse_vehicle_layout
from rig_sim.core.registry import RIG_NAMES, make_rig
from rig_sim.core.suspension import SuspensionRig
from rig_sim.core.vehicle import FullVehicleRig
from rig_sim.core.vehicle_params import CORNERS, VehicleParams, body_values, vehicle_param_vector

FS = 256.0


def road_drive(seconds: float, corners: tuple[int, ...] = (0, 1, 2, 3), seed: int = 3,
               level: tuple[float, float, float] = (1500.0, 1500.0, 12.0)) -> np.ndarray:
    """Road-like drive (0.5-15 Hz band noise, ramped) on the given corners, zero on the others."""
    n = int(seconds * FS)
    sos = signal.butter(4, [0.5, 15.0], btype="band", fs=FS, output="sos")
    x = signal.sosfilt(sos, np.random.default_rng(seed).standard_normal((n, 12)), axis=0)
    x *= np.tile(level, 4) / x.std(axis=0)
    x *= np.clip(np.minimum(np.arange(n), n - 1 - np.arange(n)) / FS, 0, 1)[:, None]
    keep = np.zeros(12, dtype=bool)
    for c in corners:
        keep[3 * c:3 * c + 3] = True
    return np.where(keep, x, 0.0)


@pytest.fixture(scope="module")
def quiet() -> FullVehicleRig:
    return FullVehicleRig(noise_pct=0.0)


def c_kernel_or_skip() -> None:
    if kernel.load_vehicle_kernel() is None:
        pytest.skip(f"no C kernel here ({kernel.vehicle_kernel_error()}): only the twin exists")


# -- channels, limits, layout ------------------------------------------------------------------
def test_channels_units_and_limits_per_corner():
    rig = make_rig("full_vehicle")
    assert "full_vehicle" in RIG_NAMES and make_rig("vehicle").name == rig.name == "full_vehicle"
    assert rig.drive_channels == [f"{c}_{n}" for c in CORNERS for n in ("Fx_cmd", "Fy_cmd", "Z_cmd")]
    assert rig.response_channels == [f"{c}_{n}" for c in CORNERS for n in ("Fx_long", "Fy_lat", "Fz_vert")]
    assert rig.drive_units == ["N", "N", "mm"] * 4 and rig.response_units == ["N"] * 12
    np.testing.assert_array_equal(rig.drive_limits, np.tile([12e3, 12e3, 110.0], 4))
    np.testing.assert_array_equal(rig.response_limits, np.tile([20e3, 20e3, 25e3], 4))
    twelve = FullVehicleRig(drive_limits=np.arange(1, 13) * 100.0)
    np.testing.assert_array_equal(twelve.drive_limits, np.arange(1, 13) * 100.0)
    with pytest.raises(ValueError, match="3 values"):
        FullVehicleRig(response_limits=(1.0, 2.0))
    with pytest.raises(InterlockTrip, match="RL_Z_cmd"):
        rig.play(np.zeros((8, 12)) + np.eye(12)[8] * 111.0)


def test_the_body_layout_is_parsed_from_the_c_file_and_filled_by_name():
    src = kernel_source(VEHICLE_SOURCE_NAME)
    assert '#include "suspension_kernel.c"' in src and "#define BM    q[0]" in src
    assert parse_vehicle_layout(src, LAYOUT) == VEHICLE_LAYOUT
    assert VEHICLE_LAYOUT.npar == 4 * LAYOUT.npar + VEHICLE_LAYOUT.nbody
    v = VehicleParams()
    p = vehicle_param_vector(v, 1 / 2048)
    q = p[VEHICLE_LAYOUT.body_offset:]
    for name, value in body_values(v).items():
        assert q[VEHICLE_LAYOUT.body[name]] == value
    rear = p[2 * LAYOUT.npar:3 * LAYOUT.npar]
    assert rear[LAYOUT.scalars["W"]] == v.rear.static_load != v.front.static_load
    with pytest.raises(ValueError, match="exactly once"):
        parse_vehicle_layout(src.replace("#define BIXX  q[1]", "#define BIXX  q[0]"), LAYOUT)
    renamed = parse_vehicle_layout(src.replace("#define KAR   q[10]", "#define KARR  q[10]"), LAYOUT)
    with pytest.raises(ValueError, match="KAR"):
        vehicle_param_vector(v, 1 / 2048, renamed)


def test_the_loaded_library_reports_the_parsed_sizes():
    c_kernel_or_skip()
    lib = ctypes.CDLL(kernel.vehicle_kernel_library())
    sizes = (ctypes.c_int * 6)()
    lib.vehicle_kernel_sizes(sizes)
    assert tuple(sizes) == (VEHICLE_LAYOUT.npar, VEHICLE_LAYOUT.nstate, VEHICLE_LAYOUT.nout, VEHICLE_LAYOUT.nbody,
                            LAYOUT.npar, LAYOUT.nstate)
    assert Path(kernel.vehicle_kernel_library()).name.startswith("vehicle_")


# -- stability ---------------------------------------------------------------------------------
def test_zero_drive_gives_exactly_zero_response_and_stays_at_rest(quiet):
    out, state, rc = quiet.simulate_controller_rate(np.zeros((512, 12)))
    assert rc == 0 and np.all(out == 0.0)
    np.testing.assert_array_equal(state, quiet.x0)
    assert np.all(quiet.play(np.zeros((512, 12))) == 0.0)
    noisy = FullVehicleRig(seed=2).play(np.zeros((2048, 12)))
    assert np.all(np.abs(noisy.mean(axis=0)) < 0.5) and np.allclose(noisy.std(axis=0), 2.5, rtol=0.1)


def test_stable_and_back_at_rest_after_a_road_level_drive(quiet):
    d = np.vstack([road_drive(8.0), np.zeros((int(2 * FS), 12))])
    y = quiet.play(d)
    assert np.all(np.isfinite(y)) and np.abs(y).max() < 15e3
    tail = y[-int(0.5 * FS):]
    assert np.abs(tail).max() < 1e-3 * np.abs(y).max()         # decays back to rest, no drift


def test_the_linearisation_is_stable_and_matches_small_signal_playouts(quiet):
    A, B, C = quiet.linearise()
    assert A.shape == (VEHICLE_LAYOUT.nstate,) * 2 and B.shape[1] == C.shape[0] == 12
    assert np.abs(np.linalg.eigvals(A)).max() < 1.0
    d = road_drive(3.0, level=(2.0, 2.0, 0.002))
    y, y_lin = quiet.play(d), quiet.linear_response(d)
    assert np.sqrt(np.mean((y - y_lin) ** 2)) < 0.03 * np.sqrt(np.mean(y ** 2))


# -- coupling through the body ----------------------------------------------------------------
def test_one_corners_drive_loads_the_others_through_the_body_but_less_than_its_own(quiet):
    y = quiet.play(road_drive(6.0, corners=(0,)))
    rms = np.sqrt(np.mean(y ** 2, axis=0)).reshape(4, 3)     # corner x (Fx, Fy, Fz)
    own = rms[0]
    assert np.all(own > 500.0)
    others = rms[1:]
    assert np.all(others > 0.01 * own)                         # every other corner's forces move
    assert np.all(others < 0.3 * own)                          # ... much less than the driven corner's
    front_right_fz = rms[1, 2]
    assert front_right_fz > 0.1 * own[2]                       # the anti-roll bar and the body, in heave
    body = quiet.simulate_controller_rate(road_drive(6.0, corners=(0,)))[0][:, -3:]
    assert np.abs(body).max(axis=0).min() > 0                  # heave, roll and pitch all move


def test_without_body_and_anti_roll_bars_the_corners_are_independent():
    rigid = FullVehicleRig(noise_pct=0.0, params={"support_rate": 1e9, "support_damping": 2e4,
                                                  "arb_front": 0.0, "arb_rear": 0.0})
    y = rigid.play(road_drive(3.0, corners=(0,)))
    rms = np.sqrt(np.mean(y ** 2, axis=0)).reshape(4, 3)
    assert np.all(rms[1:] < 1e-3 * rms[0].min())


def test_a_vehicle_corner_is_the_corner_rig_with_the_body_held():
    """With the body held and no anti-roll bar, FL is the corner rig with the same parameters."""
    v = VehicleParams(support_rate=1e9, support_damping=2e4, arb_front=0.0, arb_rear=0.0)
    veh = FullVehicleRig(noise_pct=0.0, params=v)
    corner = SuspensionRig(noise_pct=0.0, params=v.front)
    d = road_drive(2.0, corners=(0,))
    y_v = veh.play(d)[:, :3]
    y_c = corner.play(d[:, :3])
    assert np.sqrt(np.mean((y_v - y_c) ** 2)) < 1e-3 * np.sqrt(np.mean(y_c ** 2))


# -- twin, blocks, abort -------------------------------------------------------------------------
def test_twin_equals_c_kernel_on_a_short_drive(quiet):
    c_kernel_or_skip()
    d = road_drive(0.4, level=(2500.0, 2500.0, 25.0))
    out_c, st_c, rc_c = quiet.simulate_controller_rate(d, backend="c")
    out_p, st_p, rc_p = quiet.simulate_controller_rate(d, backend="python")
    assert rc_c == rc_p == 0
    np.testing.assert_allclose(out_p, out_c, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(st_p, st_c, rtol=1e-12, atol=1e-12)
    assert np.abs(st_c[-6:]).max() > 0                          # the body moved
    assert FullVehicleRig(backend="python").backend.startswith("python")


def test_blockwise_playout_equals_one_call():
    d = road_drive(2.0)
    one = FullVehicleRig(noise_pct=0.02, seed=5).play(d)
    for size in (1, 37, 128):
        playout = FullVehicleRig(noise_pct=0.02, seed=5).start_playout(d)
        blocks = []
        while not playout.done:
            blocks.append(playout.advance(size))
        assert all(b.shape[0] == size for b in blocks[:-1])
        np.testing.assert_allclose(np.concatenate(blocks), one, rtol=1e-9, atol=1e-9)


def test_ramp_down_brings_the_vehicle_to_rest(quiet):
    d = road_drive(3.0)
    playout = quiet.start_playout(d)
    playout.advance(200)
    assert playout.ramp_down(64) == 64 and playout.length == 264
    y = playout.run()
    assert y.shape == (264, 12) and np.all(np.isfinite(y)) and np.all(playout.drive[-1] == 0.0)


def test_response_limit_trips_with_the_channel_name():
    rig = FullVehicleRig(noise_pct=0.0, response_limits=np.tile([20e3, 20e3, 25e3], 4) * np.r_[[1.0] * 11, 0.02])
    with pytest.raises(InterlockTrip) as info:
        rig.play(road_drive(2.0))
    assert info.value.channel == "RR_Fz_vert" and "response limit" in info.value.reason
    assert info.value.partial_response.shape == (info.value.samples_played, 12)
