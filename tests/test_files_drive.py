"""Drive files a rig controller plays: TIME_TYPE DRIVE, per-channel full scale, the clipping report."""
from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

from ilc_drivefile.core import rpc3
from ilc_drivefile.core.files import read_time_history, write_drive, write_time_history
from ilc_drivefile.core.records import InputError, TimeHistory

FULL_SCALE = (5000.0, 0.05, 250.0)      # N, m, N m: drive limits of three actuators


def drive(n: int = 3000, over: float = 1.2, seed: int = 3) -> TimeHistory:
    """A drive whose channels reach ``over`` times their full scale (a few samples each)."""
    rng = np.random.default_rng(seed)
    x = np.tanh(rng.normal(size=(n, 3)) / 2.0) * 0.9 * np.array(FULL_SCALE)
    x[[10, 11, 500], 0] = [over * FULL_SCALE[0], -over * FULL_SCALE[0], 1.01 * FULL_SCALE[0]]
    x[777, 2] = -over * FULL_SCALE[2]
    return TimeHistory(x, 512.0, ("Fx_act", "z_act", "My_act"), ("N", "m", "N m"), source="drive")


def test_drv_suffix_writes_time_type_drive(tmp_path):
    report = write_time_history(tmp_path / "a.drv", drive())
    assert rpc3.parse_header((tmp_path / "a.drv").read_bytes())["TIME_TYPE"] == "DRIVE"
    assert rpc3.parse_header(rpc3.encode_rpc3(drive()))["TIME_TYPE"] == "RESPONSE"
    assert isinstance(report, rpc3.ClipReport) and not report.over
    write_time_history(tmp_path / "a.rsp", drive())
    assert rpc3.parse_header((tmp_path / "a.rsp").read_bytes())["TIME_TYPE"] == "RESPONSE"
    assert write_time_history(tmp_path / "a.csv", drive()) is None


def test_write_drive_is_drive_whatever_the_suffix(tmp_path):
    write_drive(tmp_path / "d.rsp", drive(), data_type="SHORT_INTEGER")
    assert rpc3.parse_header((tmp_path / "d.rsp").read_bytes())["TIME_TYPE"] == "DRIVE"


def test_float_drive_round_trip_and_report_without_clipping(tmp_path):
    th = drive()
    report = write_drive(tmp_path / "f.drv", th, full_scale=FULL_SCALE)
    back = read_time_history(tmp_path / "f.drv")
    np.testing.assert_array_equal(back.data, th.data.astype(np.float32))     # stored as they are
    assert not report.clipped
    assert [c.over_full_scale for c in report.channels] == [3, 0, 1]
    assert "beyond full scale (stored unclipped)" in report.summary()


def test_short_drive_scale_from_full_scale_and_clipping_report(tmp_path):
    th = drive()
    path = tmp_path / "s.drv"
    report = write_drive(path, th, data_type="SHORT_INTEGER", full_scale=FULL_SCALE)
    header = rpc3.parse_header(path.read_bytes())
    assert header["DATA_TYPE"] == "SHORT_INTEGER" and header["INT_FULL_SCALE"] == "32752"
    for k, fs in enumerate(FULL_SCALE, start=1):
        assert float(header[f"SCALE.CHAN_{k}"]) == fs / 32752          # count 32752 = full scale
    assert report.clipped and report.path == str(path)
    assert [(c.name, c.full_scale, c.over_full_scale) for c in report.channels] == [
        ("Fx_act", 5000.0, 3), ("z_act", 0.05, 0), ("My_act", 250.0, 1)]
    assert report.channels[0].peak == pytest.approx(1.2 * 5000.0)
    assert report.summary() == (f"{path}: 2 channel(s) clipped: 'Fx_act' 3 sample(s), peak 6000 vs full scale "
                                "5000; 'My_act' 1 sample(s), peak 300 vs full scale 250")

    back = read_time_history(path)
    scale = np.array(FULL_SCALE) / 32752
    inside = np.abs(th.data) <= np.array(FULL_SCALE)
    err = np.abs(back.data - th.data)
    assert np.all(err[inside] <= 0.5 * np.broadcast_to(scale, th.data.shape)[inside] * (1 + 1e-9))
    np.testing.assert_allclose(back.data[[10, 11, 500], 0], [5000.0, -5000.0, 5000.0], rtol=1e-12)
    assert back.data[777, 2] == pytest.approx(-250.0, rel=1e-12)


def test_short_drive_without_full_scale_uses_each_peak_and_never_clips(tmp_path):
    th = drive()
    report = write_drive(tmp_path / "p.drv", th, data_type="SHORT_INTEGER")
    assert not report.over and all(c.full_scale is None for c in report.channels)
    back = read_time_history(tmp_path / "p.drv")
    peak = np.abs(th.data).max(axis=0)
    assert np.all(np.abs(back.data - th.data).max(axis=0) <= 0.5 * peak / 32752 * (1 + 1e-9))


def test_full_scale_by_name_and_one_for_all(tmp_path):
    th = drive()
    by_name = write_drive(tmp_path / "a.drv", th, data_type="SHORT_INTEGER",
                          full_scale={"My_act": 250.0, "Fx_act": 5000.0, "z_act": 0.05})
    assert [c.full_scale for c in by_name.channels] == list(FULL_SCALE)
    one = write_drive(tmp_path / "b.drv", th, data_type="SHORT_INTEGER", full_scale=10_000.0)
    assert [c.over_full_scale for c in one.channels] == [0, 0, 0]


@pytest.mark.parametrize("full_scale,text", [
    ((1.0, 2.0), "2 value(s) for 3 channel(s)"),
    ((1.0, -2.0, 3.0), "channel 'z_act': must be positive and finite, got -2"),
    ((1.0, float("nan"), 3.0), "got nan"),
    ({"Fx_act": 1.0}, "no full scale for channel(s) 'z_act', 'My_act'"),
])
def test_bad_full_scale(tmp_path, full_scale, text):
    with pytest.raises(InputError) as err:
        write_drive(tmp_path / "x.drv", drive(), data_type="SHORT_INTEGER", full_scale=full_scale)
    assert str(err.value).startswith(f"{tmp_path / 'x.drv'}: full_scale: ") and text in str(err.value)
    assert not (tmp_path / "x.drv").exists()


def test_refuse_to_clip_writes_nothing(tmp_path):
    path = tmp_path / "keep.drv"
    write_drive(path, drive(over=0.5), data_type="SHORT_INTEGER", full_scale=FULL_SCALE)
    before = path.read_bytes()
    with pytest.raises(InputError, match=r"keep\.drv: DESC\.CHAN_1: channel 'Fx_act' has 3 sample\(s\) beyond its "
                                         r"full scale 5000 \(peak 6000\); nothing written$"):
        write_drive(path, drive(), data_type="SHORT_INTEGER", full_scale=FULL_SCALE, on_clip="refuse")
    assert path.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["keep.drv"]


@pytest.fixture()
def ext_rpc3():
    mod = pytest.importorskip("rpc3.rpc3", reason="independent RPC III implementation rpc3-file not installed")
    mod.progressbar = False
    return mod


@pytest.mark.parametrize("data_type", ["SHORT_INTEGER", "FLOATING_POINT"])
def test_rpc3_file_reads_our_drives(tmp_path, ext_rpc3, data_type):
    """The independent reader gets our drive's values within the quantisation (clipped where reported)."""
    th = drive(n=5000)
    path = tmp_path / "ext.drv"
    write_drive(path, th, data_type=data_type, full_scale=FULL_SCALE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        channels, _ = ext_rpc3.read(str(path))
    ours = read_time_history(path)
    assert [c.name for c in channels] == list(th.channel_names)
    for i, c in enumerate(channels):
        assert c.data.size == 5000 and c.dt == pytest.approx(1 / 512)
        np.testing.assert_allclose(c.data, ours.data[:, i], rtol=1e-6, atol=FULL_SCALE[i] * 1e-9)
    if data_type == "SHORT_INTEGER":
        limit = np.array(FULL_SCALE)
        err = np.abs(ours.data - np.clip(th.data, -limit, limit))
        assert np.all(err <= 0.5 * limit / 32752 * (1 + 1e-9))
