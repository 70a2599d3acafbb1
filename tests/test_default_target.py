"""The embedded default target: content, spectrum, reproducibility, packaging."""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from ilc_drivefile.core import rpc3
from ilc_drivefile.core.targets import DEFAULT_TARGET_CHANNELS, default_target

REPO = Path(__file__).resolve().parents[1]
if str(REPO / "scripts") not in sys.path:
    sys.path.insert(0, str(REPO / "scripts"))

from road_target import iso8608_profile, synthesize_road_target  # noqa: E402  (scripts/, not the package)

PKG = REPO / "ros2_ws" / "src" / "ilc_drivefile"
DATA_FILE = PKG / "ilc_drivefile" / "data" / "default_target.rsp"


@pytest.fixture(scope="module")
def target():
    return default_target()


def test_shape_names_units_rate(target):
    assert target.channel_names == DEFAULT_TARGET_CHANNELS == ("Fx_long", "Fy_lat", "Fz_vert")
    assert target.units == ("N", "N", "N")
    assert target.sample_rate == 256.0
    assert target.duration >= 21.0 and target.num_samples == 21 * 256


def test_shipped_file_is_floating_point_rpc3():
    header = rpc3.parse_header(DATA_FILE.read_bytes())
    assert header["DATA_TYPE"] == "FLOATING_POINT" and header["FILE_TYPE"] == "TIME_HISTORY"


def test_starts_and_ends_at_zero_with_tapers(target):
    d = target.data
    assert np.all(d[0] == 0.0) and np.all(d[-1] == 0.0)
    peak = np.abs(d).max(axis=0)
    n = int(0.1 * target.sample_rate)
    assert np.all(np.abs(d[:n]).max(axis=0) < 0.05 * peak)
    assert np.all(np.abs(d[-n:]).max(axis=0) < 0.05 * peak)


def test_zero_mean_and_amplitudes(target):
    d = target.data
    assert np.all(np.abs(d.mean(axis=0)) < 1.0)                 # N: preload and offsets removed
    lo, hi = d.min(axis=0), d.max(axis=0)
    peak = np.maximum(-lo, hi)
    assert 2000 < peak[0] < 4500 and 2000 < peak[1] < 4500      # longitudinal, lateral about +-3 kN
    assert 4000 < peak[2] < 6500                                 # vertical about +-5 kN
    assert np.all(lo < -1500) and np.all(hi > 1500)              # both signs on every channel


def test_spectrum_band(target):
    f, p = signal.welch(target.data, fs=target.sample_rate, nperseg=1024, axis=0)
    total = p.sum(axis=0)
    below15 = p[f < 15].sum(axis=0) / total
    above50 = p[f > 50].sum(axis=0) / total
    assert np.all(below15 > 0.8), below15
    assert np.all(above50 < 1e-4), above50


def test_regeneration_matches_shipped_file(target):
    fresh = synthesize_road_target()
    np.testing.assert_array_equal(target.data, fresh.data.astype(np.float32))   # float32 storage, exactly


def test_generator_script_check():
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "make_default_target"), "--check"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "matches a fresh build" in out.stdout


def test_found_when_installed_as_a_zip(tmp_path):
    """importlib.resources finds the file inside a zipped package as well as in the tree."""
    archive = tmp_path / "pkg.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for f in (PKG / "ilc_drivefile").rglob("*"):
            if f.is_file() and "__pycache__" not in f.parts:
                z.write(f, f.relative_to(PKG))
    code = ("import ilc_drivefile.core.targets as t; th = t.default_target(); "
            "assert '.zip' in t.__file__; print(th.num_samples, th.channel_names)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(archive), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert "5376" in out.stdout


def test_the_installed_package_holds_the_data_files():
    """The package as colcon installed it (first on the path) ships both target files."""
    from importlib import resources
    import ilc_drivefile
    assert "install" in ilc_drivefile.__file__
    for name in ("default_target.rsp", "full_vehicle_target.rsp"):
        ref = resources.files("ilc_drivefile.data").joinpath(name)
        assert ref.is_file() and ref.read_bytes()[:6] == b"FORMAT", name


def test_iso8608_profile_level():
    """The road generator has the ISO 8608 class D PSD: Gd(0.1 cycle/m) = 1024e-6 m^3."""
    dx = 0.05
    z = iso8608_profile(4000.0, dx, "D", np.random.default_rng(3))
    f, p = signal.welch(z, fs=1 / dx, nperseg=8192)
    band = (f > 0.05) & (f < 1.0)
    gd0 = np.median(p[band] * (f[band] / 0.1) ** 2)
    assert gd0 == pytest.approx(1024e-6, rel=0.15)
