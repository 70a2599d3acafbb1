"""The suspension kernel: the C file's layout is the Python layout, the pure-Python twin equals
the C kernel through the bump and rebound stops, and block-wise simulation equals one call."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig_sim.core import kernel
from rig_sim.core.base import cosine_ramp
from rig_sim.core.kernel.layout import LAYOUT, kernel_source, parse_layout
from rig_sim.core.params import SuspensionParams, kernel_values, param_vector
from rig_sim.core.published import benign_linear_rig, published_rig
from rig_sim.core.suspension import SuspensionRig

FS = 256.0
RIG_SIM_SRC = str(Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "rig_sim")


def stop_drive() -> np.ndarray:
    """2.5 s: the vertical command goes 45 mm into jounce and 95 mm into rebound, with
    longitudinal and lateral force content on top (N, N, mm)."""
    n = int(2.5 * FS)
    t = np.arange(n) / FS
    w = np.sin(np.pi * t / t[-1]) ** 2
    z = np.interp(t, [0, 0.6, 1.4, 2.1, 2.5], [0, 45, -95, -20, 0])
    return np.column_stack([1500 * np.sin(2 * np.pi * 3 * t) * w, -1200 * np.sin(2 * np.pi * 5 * t) * w, z])


def c_kernel_or_skip() -> None:
    if kernel.load_kernel() is None:
        pytest.skip(f"no C kernel here ({kernel.kernel_error()}): only the twin exists")


# -- the layout ------------------------------------------------------------------------------
def test_layout_is_parsed_from_the_c_file_and_python_fills_every_slot_by_name():
    src = kernel_source()
    assert "#define GB    p[3]" in src and "#define M(i)  p[38 + (i)]" in src
    assert parse_layout(src) == LAYOUT
    assert (LAYOUT.npar, LAYOUT.nstate, LAYOUT.ni, LAYOUT.nout) == (74, 31, 16, 6)
    scalars, vectors = kernel_values(SuspensionParams(), 1 / 2048)
    assert set(scalars) == set(LAYOUT.scalars) and set(vectors) == set(LAYOUT.vectors)
    p = SuspensionParams()
    v = param_vector(p, 1 / 2048)
    assert v[LAYOUT.scalars["GB"]] == p.bump_gap and v[LAYOUT.scalars["GR"]] == p.rebound_gap
    assert list(v[LAYOUT.vectors["A"]:LAYOUT.vectors["A"] + 3]) == list(p.piston_area)
    assert v[LAYOUT.scalars["DT"]] == 1 / 2048


def test_a_layout_python_does_not_know_is_refused():
    src = kernel_source()
    renamed = src.replace("#define GB    p[3]", "#define GAP   p[3]")
    with pytest.raises(ValueError, match="GAP"):
        param_vector(SuspensionParams(), 1 / 2048, parse_layout(renamed))
    with pytest.raises(ValueError, match="exactly once"):
        parse_layout(src.replace("#define GB    p[3]", "#define GB    p[4]"))
    with pytest.raises(ValueError, match="RIG_NPAR"):
        parse_layout(src.replace("#define RIG_NPAR   74", ""))


def test_the_loaded_library_reports_the_parsed_sizes():
    c_kernel_or_skip()
    import ctypes
    lib = ctypes.CDLL(kernel.kernel_library())
    sizes = (ctypes.c_int * 4)()
    lib.rig_kernel_sizes(sizes)
    assert tuple(sizes) == (LAYOUT.npar, LAYOUT.nstate, LAYOUT.ni, LAYOUT.nout)
    assert Path(kernel.kernel_library()).name.startswith("suspension_")


# -- the twin against the C kernel ------------------------------------------------------------
@pytest.mark.parametrize("top_mount_rate", [1.0e6, 0.0])
def test_twin_equals_c_kernel_through_the_bump_and_rebound_stops(top_mount_rate):
    c_kernel_or_skip()
    rig = SuspensionRig(noise_pct=0.0, params={"top_mount_rate": top_mount_rate})
    d = stop_drive()
    # the spindle's vertical travel really passes both gaps (state 2 after every file sample)
    st, z = rig.x0.copy(), []
    for k in range(d.shape[0]):
        kernel.simulate(rig.upsample_block(d, k, k + 1), rig.pvec, st, backend="c")
        z.append(st[2])
    assert max(z) > rig.params.bump_gap + 0.010           # 10 mm into the jounce bumper
    assert min(z) < -rig.params.rebound_gap - 0.010       # 10 mm into the rebound stop
    out_c, st_c, rc_c = rig.simulate_controller_rate(d, backend="c")
    out_p, st_p, rc_p = rig.simulate_controller_rate(d, backend="python")
    assert rc_c == rc_p == 0
    np.testing.assert_allclose(out_p, out_c, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(st_p, st_c, rtol=1e-12, atol=1e-12)
    assert (st_c[15] != 0.0) == (top_mount_rate > 0)       # the strut force state is in use


def test_twin_rig_plays_like_the_c_rig():
    c_kernel_or_skip()
    d = stop_drive()[:256]
    y_c = SuspensionRig(seed=4, backend="c").play(d)
    y_p = SuspensionRig(seed=4, backend="python").play(d)
    np.testing.assert_allclose(y_p, y_c, rtol=1e-12, atol=1e-9)
    assert SuspensionRig(backend="python").backend.startswith("python")


# -- block-wise equals one call ------------------------------------------------------------------
def test_kernel_state_carries_between_calls():
    rig = SuspensionRig(noise_pct=0.0)
    cmd = rig.upsample_block(stop_drive(), 0, 640)
    one = rig.x0.copy()
    out_one, _ = kernel.simulate(cmd, rig.pvec, one)
    parts, st = [], rig.x0.copy()
    for a, b in ((0, 1), (1, 777), (777, 3000), (3000, cmd.shape[0])):
        out, rc = kernel.simulate(cmd[a:b], rig.pvec, st)
        assert rc == 0
        parts.append(out)
    np.testing.assert_allclose(np.concatenate(parts), out_one, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(st, one, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("make", [lambda: SuspensionRig(noise_pct=0.05, seed=3),
                                  lambda: benign_linear_rig(seed=3), lambda: published_rig(seed=3)],
                         ids=["suspension", "linear", "published"])
def test_blockwise_playout_equals_one_call(make):
    d = stop_drive()
    if make().name == "published":
        d = d * 1e-3
    one = make().play(d)
    for size in (1, 37, 128):
        playout = make().start_playout(d)
        blocks = []
        while not playout.done:
            blocks.append(playout.advance(size))
        assert all(b.shape[0] == size for b in blocks[:-1])
        np.testing.assert_allclose(np.concatenate(blocks), one, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(playout.response(), one, rtol=1e-9, atol=1e-9)


def test_upsampling_a_block_is_the_rows_of_the_whole_interpolation():
    rig = SuspensionRig()
    d = stop_drive()
    whole = rig.upsample_block(d, 0, d.shape[0])
    L = rig.upsample
    for a, b in ((0, 5), (5, 6), (100, 300), (d.shape[0] - 3, d.shape[0])):
        np.testing.assert_array_equal(rig.upsample_block(d, a, b), whole[a * L:b * L])
    assert np.all(whole[-L:] == whole[-L])                  # held at the last sample


def test_ramp_down_replaces_the_rest_of_the_drive_by_a_cosine_to_zero():
    d = stop_drive()
    playout = SuspensionRig(noise_pct=0.0).start_playout(d)
    playout.advance(100)
    m = playout.ramp_down(64)
    assert m == 64 and playout.length == 164 and playout.ramp_start == 100
    np.testing.assert_array_equal(playout.drive[:100], d[:100])
    np.testing.assert_allclose(playout.drive[100:], d[100] * cosine_ramp(64)[:, None])
    assert np.all(playout.drive[-1] == 0.0)
    y = playout.run()
    assert y.shape == (164, 3) and np.all(np.isfinite(y))


# -- the build -------------------------------------------------------------------------------------
def _backend_in_subprocess(env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    env = dict(os.environ, **env_extra)
    env["PYTHONPATH"] = RIG_SIM_SRC + os.pathsep + env.get("PYTHONPATH", "")
    code = ("import warnings, numpy as np; warnings.simplefilter('default')\n"
            "from rig_sim.core.suspension import SuspensionRig\n"
            "r = SuspensionRig(); print(r.backend); print(r.play(np.zeros((16, 3))).shape)")
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


def test_kernel_is_compiled_into_the_cache_keyed_by_the_source_hash(tmp_path):
    if not any(os.access(os.path.join(p, "cc"), os.X_OK) for p in os.environ.get("PATH", "").split(os.pathsep)):
        pytest.skip("no cc on PATH")
    out = _backend_in_subprocess({"RIG_SIM_CACHE": str(tmp_path)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["c", "(16, 3)"]
    from rig_sim.core.kernel.build import library_path
    libs = list(tmp_path.glob("suspension_*.so"))
    assert [p.name for p in libs] == [library_path(kernel_source()).name]
    assert library_path(kernel_source() + "\n/* changed */\n").name != libs[0].name


@pytest.mark.slow
def test_without_a_compiler_or_with_pure_python_the_twin_runs(tmp_path):
    out = _backend_in_subprocess({"RIG_SIM_PURE_PYTHON": "1"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["python (RIG_SIM_PURE_PYTHON is set)", "(16, 3)"]
    out = _backend_in_subprocess({"RIG_SIM_CACHE": str(tmp_path / "empty"), "CC": str(tmp_path / "no-cc")})
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("python (") and "(16, 3)" in out.stdout
    assert "C kernel unavailable" in out.stderr
