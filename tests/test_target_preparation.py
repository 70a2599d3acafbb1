"""Target preparation (core/targetprep.py): resampling, units, offsets, drift, the out-of-band floor
and the band filter, each measured on records whose answer is known; and through iterate: a 512 Hz
target in kN on the 256 Hz default rig is resampled, converted and converges, a target whose
out-of-band content exceeds the tolerance is refused in one line before anything is played, or
converges with target_band_filter:=true."""
from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter

from helpers.inprocess import ModelRig
from ilc_drivefile.core.records import InputError, TimeHistory
from ilc_drivefile.core.targetprep import (PrepOptions, UnitError, band_limit, highpass, offsets, out_of_band_pct,
                                           prepare_target, rate_ratio, resample, unit_factor)


def _sines(fs: float, seconds: float, parts: list[tuple[float, float]]) -> np.ndarray:
    t = np.arange(int(round(fs * seconds))) / fs
    return sum(a * np.sin(2 * np.pi * f * t) for f, a in parts)[:, None]


@pytest.mark.parametrize("source,rig,up,down", [(512, 256, 1, 2), (409.6, 256, 5, 8), (1024, 256, 1, 4),
                                                 (2048, 256, 1, 8), (1000, 256, 32, 125), (100, 256, 64, 25)])
def test_the_ratio_of_two_lab_rates_is_found_exactly(source, rig, up, down):
    r = rate_ratio(source, rig)
    assert (r.up, r.down, r.exact) == (up, down, True)
    assert r.achieved_hz == pytest.approx(rig, rel=1e-15) and "exact" in r.describe()


def test_a_ratio_with_large_terms_is_approximated_and_its_rate_error_stated():
    r = rate_ratio(300.3, 256.0)                       # 2560/3003: terms above 1000
    assert not r.exact and max(r.up, r.down) <= 1000
    assert abs(r.rate_error) < 1e-6 and "ppm" in r.describe()
    assert math.isclose(r.achieved_hz, 300.3 * r.up / r.down)
    with pytest.raises(ValueError, match="positive"):
        rate_ratio(0.0, 256.0)


def test_resampling_keeps_the_band_and_removes_what_would_alias():
    """512 -> 256 Hz: a 10 Hz sine comes through to 1e-3 (away from the ends); a 200 Hz sine, which
    would alias to 56 Hz without the filter, is removed."""
    x = _sines(512.0, 8.0, [(10.0, 1.0)])
    y = resample(x, rate_ratio(512, 256))
    ref = _sines(256.0, 8.0, [(10.0, 1.0)])
    assert y.shape == ref.shape
    inner = slice(64, -64)
    assert np.abs(y[inner] - ref[inner]).max() < 1e-3
    alias = resample(_sines(512.0, 8.0, [(200.0, 1.0)]), rate_ratio(512, 256))
    assert np.sqrt(np.mean(alias[inner] ** 2)) < 1e-3


def test_units_convert_by_name_and_refuse_what_they_cannot():
    assert unit_factor("kN", "N") == 1000.0 and unit_factor("mm", "m") == 1e-3 and unit_factor("m", "mm") == 1000.0
    assert unit_factor("kN.m", "N·m") == 1000.0 and unit_factor("N", "N") == 1.0
    with pytest.raises(UnitError, match="'furlong' is not one iterate converts"):
        unit_factor("furlong", "m")
    with pytest.raises(UnitError, match="'mm' is a length, the rig's 'N' a force"):
        unit_factor("mm", "N")


def test_offsets_and_the_drift_high_pass():
    fs = 256.0
    t = np.arange(int(20 * fs)) / fs
    signal = np.sin(2 * np.pi * 5.0 * t)
    x = (signal + 3.0 + 0.5 * np.sin(2 * np.pi * 0.01 * t))[:, None]   # an offset and a slow drift
    assert offsets(x, "mean", fs)[0] == pytest.approx(x.mean())
    assert offsets(x, "start", fs)[0] == pytest.approx(x[:256].mean())
    assert offsets(x, "none", fs)[0] == 0.0
    y = highpass(x - offsets(x, "mean", fs), fs, 0.1)
    inner = slice(int(2 * fs), -int(2 * fs))
    assert np.abs(y[inner, 0] - signal[inner]).max() < 0.05 * np.abs(signal).max()
    assert np.abs(x[inner, 0] - x.mean() - signal[inner]).max() > 0.2       # the drift was there


def test_the_out_of_band_floor_is_the_rms_above_the_band_and_the_band_filter_removes_it():
    x = _sines(256.0, 16.0, [(10.0, 1.0), (70.0, 0.05)])
    floor = out_of_band_pct(x, 256.0, 50.0)[0]
    assert floor == pytest.approx(100 * 0.05 / math.sqrt(1 + 0.05 ** 2), rel=1e-9)
    y = band_limit(x, 256.0, 50.0)
    assert out_of_band_pct(y, 256.0, 50.0)[0] < 1e-9
    np.testing.assert_allclose(y, _sines(256.0, 16.0, [(10.0, 1.0)]), atol=1e-9)


def test_the_floor_is_taken_on_the_played_record_with_its_leads():
    """With the campaign's lead-in and lead-out of zeros a target that ends away from zero has a step
    there, which no band-limited drive follows: it counts in the floor and stays after the band
    filter; a target that starts and ends at zero keeps none after it."""
    from ilc_drivefile.core.signals import cosine_taper
    fs, lead = 256.0, 256
    step_end = _sines(fs, 8.0, [(10.0, 1.0)]) + 1.0          # ends at 1, not 0
    tapered = (_sines(fs, 8.0, [(10.0, 1.0), (70.0, 0.05)])[:, 0] * cosine_taper(2048, 256))[:, None]
    assert out_of_band_pct(step_end, fs, 50.0, 0)[0] < 1e-9 < out_of_band_pct(step_end, fs, 50.0, lead)[0]
    assert out_of_band_pct(band_limit(step_end, fs, 50.0, lead), fs, 50.0, lead)[0] > 0.1
    assert out_of_band_pct(tapered, fs, 50.0, lead)[0] > 3.0
    assert out_of_band_pct(band_limit(tapered, fs, 50.0, lead), fs, 50.0, lead)[0] < 0.05


def test_prepare_target_runs_the_steps_in_order_and_reports_each():
    x = np.hstack([_sines(512.0, 10.0, [(3.0, 2.0)]), _sines(512.0, 10.0, [(5.0, 1.0)]) + 0.5])
    th = TimeHistory(data=x, sample_rate=512.0, channel_names=("Fx", "Fz"), units=("kN", "kN"), source="road.rsp")
    out, rep = prepare_target(th, 256.0, ["N", "N"], PrepOptions(offset="mean", band_high_hz=50.0))
    assert out.sample_rate == 256.0 and out.num_samples == 2560 and out.units == ("N", "N")
    assert [s["step"] for s in rep["steps"]] == ["units", "resample", "offset", "highpass", "band_filter"]
    assert [s["applied"] for s in rep["steps"]] == [True, True, True, False, False]
    assert abs(out.data[:, 1].mean()) < 1e-6 * 1000 and np.abs(out.data[:, 0]).max() == pytest.approx(2000, rel=1e-3)
    assert rep["steps"][1]["up"] == 1 and rep["steps"][1]["down"] == 2 and rep["steps"][1]["exact"]
    assert set(rep["out_of_band"]["floor_pct"]) == {"Fx", "Fz"}
    with pytest.raises(InputError, match=r"road.rsp: sample_rate: .*target_resample:=true"):
        prepare_target(th, 256.0, ["N", "N"], PrepOptions(resample=False))
    with pytest.raises(InputError, match=r"road.rsp: channel Fz: 'kN' is a force, the rig's 'mm' a length"):
        prepare_target(th, 256.0, ["N", "mm"], PrepOptions())


# -- through iterate, on the default rig's model ---------------------------------------------
def write_road_file(path, th: TimeHistory, rate: float, unit: str, extra=None) -> None:
    """``th`` (a 256 Hz target in N) as a road-load file at ``rate`` in ``unit`` (kN), with ``extra``
    (samples at the file's rate, added to the file's values) on top."""
    from ilc_drivefile.core.files import write_time_history
    up = resample(th.data, rate_ratio(th.sample_rate, rate)) / unit_factor(unit, "N")
    if extra is not None:
        up = up + extra
    write_time_history(path, TimeHistory(data=up, sample_rate=rate, channel_names=th.channel_names,
                                         units=(unit,) * th.num_channels, source=str(path)))


def run_node(ros, tmp_path, name, rig, **params):
    from ilc_drivefile.iterate import run_iterate
    from ilc_drivefile.node import IlcNode
    ilc = ros.add(IlcNode(context=ros.context, node_name=name, parameter_overrides=[Parameter("report_every_iteration", value=False),
        Parameter("output_dir", value=str(tmp_path / name)), *[Parameter(k, value=v) for k, v in params.items()]]))
    ilc.rig = rig
    out, err = io.StringIO(), io.StringIO()
    code = run_iterate(ilc, out, err=err)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.slow
def test_a_512_hz_target_in_kN_on_the_256_hz_default_rig_is_resampled_converted_and_converges(ros, tmp_path):
    from ilc_drivefile.core.targets import default_target
    t = default_target()
    road = tmp_path / "road_512.rsp"
    write_road_file(road, t, 512.0, "kN")
    rig = ModelRig(noise_pct=0.0)
    code, out, err = run_node(ros, tmp_path, "kn512", rig, target_file=str(road))
    assert code == 0, out + err
    run = tmp_path / "kn512" / "latest"
    s = json.loads((run / "summary.json").read_text())
    prep = s["target_preparation"]
    steps = {st["step"]: st for st in prep["steps"]}
    assert steps["resample"]["applied"] and (steps["resample"]["up"], steps["resample"]["down"]) == (1, 2)
    assert steps["units"]["applied"] and steps["units"]["channels"]["Fz_vert"] == {"from": "kN", "to": "N",
                                                                                    "factor": 1000.0}
    assert prep["samples"] == t.num_samples and prep["sample_rate"] == 256.0
    assert max(prep["out_of_band"]["floor_pct"].values()) < 0.2
    assert s["converged"] and max(s["iterations"][-1]["rms_error_pct"]) < 1.0
    report = (run / "report.md").read_text()
    assert "## Target preparation" in report and "512 Hz -> 256 Hz by 1/2 (exact)" in report
    assert "Fz_vert: kN → N (×1000)" in report


@pytest.mark.slow
def test_content_above_the_band_beyond_the_tolerance_is_refused_or_band_filtered(ros, tmp_path):
    """3 % of Fz_vert's RMS at 70 Hz (inside the 512 Hz file and the 256 Hz rig, above the 50 Hz band):
    refused in one line naming the channel and its floor before anything is played; with
    target_band_filter:=true the target is band-limited and converges."""
    from ilc_drivefile.core.targets import default_target
    t = default_target()
    n = int(round(t.num_samples * 2))
    rms = np.sqrt(np.mean(t.data ** 2, axis=0)) / 1000.0
    extra = np.zeros((n, 3))
    extra[:, 2] = 0.03 * math.sqrt(2) * rms[2] * np.sin(2 * np.pi * 70.0 * np.arange(n) / 512.0)
    from ilc_drivefile.core.signals import cosine_taper
    extra *= cosine_taper(n, 512)[:, None]
    road = tmp_path / "rough.rsp"
    write_road_file(road, t, 512.0, "kN", extra)
    rig = ModelRig(noise_pct=0.0)
    code, out, err = run_node(ros, tmp_path, "refused", rig, target_file=str(road))
    assert code == 2 and rig.played == [], out + err
    (line,) = err.splitlines()
    assert line.startswith(f"iterate: error: {road}: channel Fz_vert: 2.9") and "band_high_hz (50 Hz)" in line
    assert "tolerance is 1 %" in line and "target_band_filter:=true" in line
    assert not (tmp_path / "refused").exists()
    code, out, err = run_node(ros, tmp_path, "filtered", ModelRig(noise_pct=0.0), target_file=str(road),
                              target_band_filter=True)
    assert code == 0, out + err
    s = json.loads((tmp_path / "filtered" / "latest" / "summary.json").read_text())
    oob = s["target_preparation"]["out_of_band"]
    assert oob["floor_pct"]["Fz_vert"] == pytest.approx(2.95, abs=0.1) and oob["after_band_filter_pct"]["Fz_vert"] < 0.01
    assert s["converged"]
