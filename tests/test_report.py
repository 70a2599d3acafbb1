"""The run report (figures, report.md, damage ratios) and the console progress line."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest

from conftest import road_like_target

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from rig_sim.core.published import benign_linear_rig
    rig = benign_linear_rig()
    target = road_like_target(4.0)
    cfg = CampaignConfig(method="qnilc", identification_s=16.0, nfft=256, max_iterations=4, tolerance_pct=2.0)
    result = run_campaign(rig, target, cfg)
    run = tmp_path_factory.mktemp("run")
    from ilc_drivefile.report import write_report
    out = write_report(run, result, target, rig.sample_rate, rig.response_channels, rig.response_units,
                       rig.drive_channels, rig.drive_units, slope_m=4.0)
    return {"rig": rig, "target": target, "result": result, "run": run, "out": out}


@pytest.mark.slow
def test_every_figure_is_a_png_and_report_md_links_it(finished):
    from ilc_drivefile.report import FIGURES
    rep = finished["out"]["report"]
    assert set(rep["figures"]) == set(FIGURES)
    md = (finished["run"] / "report.md").read_text()
    for key, name in rep["figures"].items():
        data = (finished["run"] / name).read_bytes()
        assert data[:8] == PNG and len(data) > 5000, name
        assert f"]({name})" in md
    assert rep["markdown"] == "report.md"
    json.dumps(finished["out"], allow_nan=False)        # mergeable into summary.json as is


def test_report_states_the_errors_and_the_damage(finished):
    from ilc_drivefile.core.damage import damage_ratio
    result, target = finished["result"], finished["target"]
    rep = finished["out"]["report"]
    last = result.iterations[-1]
    assert rep["final"]["iteration"] == last.iteration
    assert rep["final"]["max_rms_error_pct"] == pytest.approx(last.max_rms_error_pct, abs=1e-6)
    dmg = rep["pseudo_damage"]
    assert dmg["slope_m"] == 4.0 and dmg["iteration"] == last.iteration
    ratio = damage_ratio(last.response, target, 4.0)
    names = finished["rig"].response_channels
    assert [dmg["channels"][n]["ratio"] for n in names] == pytest.approx(ratio, abs=1e-6)
    # a response within ~2 % of its target carries about the target's damage
    assert result.converged and np.all(np.abs(ratio - 1.0) < 0.15)
    md = (finished["run"] / "report.md").read_text()
    assert "converged" in md and "m = 4" in md
    for n in names:
        assert n in md
    for r in result.iterations:
        assert f"{r.max_rms_error_pct:.3f}" in md


def test_every_file_is_written_atomically(finished):
    names = sorted(p.name for p in finished["run"].iterdir())
    assert not [n for n in names if n.startswith(".")]            # no temporary file left
    assert names == sorted(["report.md"] + list(finished["out"]["report"]["figures"].values()))


@pytest.mark.slow
def test_the_report_uses_the_results_final_response(tmp_path):
    """The core keeps only the last accepted response, as ``result.final_response``."""
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from ilc_drivefile.report import final_response, write_report
    from rig_sim.core.published import benign_linear_rig
    rig, target = benign_linear_rig(), road_like_target(2.0)
    result = run_campaign(rig, target, CampaignConfig(method="classical", identification_s=16.0, nfft=256,
                                                      max_iterations=1))
    assert result.iterations[0].response is None and result.final_response is not None
    k, y, errs = final_response(result)
    assert k == 1 and y is result.final_response and list(errs) == list(result.iterations[-1].rms_error_pct)
    out = write_report(tmp_path, result, target, 256.0, rig.response_channels, rig.response_units,
                       rig.drive_channels, rig.drive_units)
    assert "target_vs_response" in out["report"]["figures"] and out["report"]["pseudo_damage"]


def test_report_of_a_campaign_that_failed_before_any_iteration(tmp_path):
    from ilc_drivefile.core.campaign import CampaignConfig, CampaignResult, Failure
    from ilc_drivefile.report import write_report
    res = CampaignResult(config=CampaignConfig(), sample_rate=256.0, failure=Failure("rig", "RigError: no rig"),
                         stop_reason="RigError: no rig")
    out = write_report(tmp_path, res, road_like_target(2.0), 256.0, ["a", "b", "c"], ["N"] * 3, ["u"] * 3, ["N"] * 3)
    assert out["report"]["figures"] == {} and out["report"]["notes"]
    assert "no rig" in (tmp_path / "report.md").read_text()


# -- console progress -------------------------------------------------------------------------
class _Tty(io.StringIO):
    def isatty(self):
        return True


class _Block:
    def __init__(self, first, n, total):
        class C:
            samples = [0.0] * n
        self.first_sample, self.total_samples, self.channels = first, total, [C()]


def test_progress_is_quiet_when_not_a_terminal():
    from ilc_drivefile.core.campaign import Playout
    from ilc_drivefile.progress import ConsoleProgress
    out = io.StringIO()
    p = ConsoleProgress(out=out, interval_s=0.01)
    drive = np.zeros((1000, 3))
    p.playout_started("identification", -1, drive)
    p.on_force_block(_Block(0, 500, 1000))
    p.playout_done(Playout("identification", -1, drive, drive, 0.5))
    p.close()
    assert out.getvalue() == "" and not p.enabled


def test_progress_shows_percentage_and_time_left_then_clears():
    from ilc_drivefile.core.campaign import Playout
    from ilc_drivefile.progress import ConsoleProgress
    out = _Tty()
    p = ConsoleProgress(out=out, interval_s=0.01)
    drive = np.zeros((1000, 3))
    p.playout_started("identification", -1, drive)
    assert "identification" in p.line() and "elapsed" in p.line()        # no rate known yet
    p.on_force_block(_Block(0, 250, 1000))
    frac, _ = p.fraction()
    assert frac == 0.25
    line = p.line()
    assert " 25 %" in line and "left" in line
    p.playout_done(Playout("identification", -1, drive, drive, 2.0))
    assert p.line() == ""
    # without blocks, the speed of the playouts before gives the fraction
    p.playout_started("iteration", 3, drive)
    frac, _ = p.fraction()
    assert frac is not None and 0 <= frac < 0.1 and "iteration k=3" in p.line()
    p.playout_done(Playout("iteration", 3, drive, drive, 2.0))
    p.close()
    text = out.getvalue()
    assert "%" in text and text.endswith("\r")                        # the line was wiped at the end


@pytest.mark.parametrize("n,nper", [(5376, 1024), (1000, 256), (777, 777), (4097, 513)])
def test_the_psd_figure_welch_is_scipy_welch(n, nper):
    """The report's numpy Welch PSD (no scipy.signal import in the campaign's process) equals scipy's."""
    from scipy.signal import welch as scipy_welch
    from ilc_drivefile.report.figures import welch
    x = np.random.default_rng(n).standard_normal(n) * 300.0 + 12.0
    f, p = welch(x, 256.0, nper)
    fs, ps = scipy_welch(x, fs=256.0, nperseg=nper)
    np.testing.assert_allclose(f, fs, rtol=1e-12)
    np.testing.assert_allclose(p, ps, rtol=1e-10, atol=1e-14 * ps.max())
