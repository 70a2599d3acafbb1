"""Sign-off criteria: per-channel tolerances, damage and peak ratio bands stop the campaign when
they hold and not before; the summary says which held; bad settings are refused in one line."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import road_like_target
from ilc_drivefile.core.campaign import CampaignConfig, CampaignError, SignOff, SignOffError, run_campaign
from ilc_drivefile.core.campaign.signoff import evaluate, peak_ratio
from ilc_drivefile.core.damage import damage_ratio
from ilc_drivefile.parameters import ParameterError, settings_from_values
from ilc_drivefile.summary import summary_dict
from rig_sim.core.published import benign_linear_rig


def _classical(**kw) -> CampaignConfig:
    """Classical 0.5 on the linear rig: every channel's error halves per iteration (90, 45, 22, ...)."""
    return CampaignConfig(**{"method": "classical", "gain": 0.5, "identification_s": 16.0, "nfft": 256,
                             "max_iterations": 12, **kw})


def _run(cfg: CampaignConfig):
    return run_campaign(benign_linear_rig(noise_pct=0.0), road_like_target(seconds=6.0), cfg, keep_histories=True)


def test_per_channel_tolerances_stop_the_campaign_when_they_hold_and_not_before():
    tol = (30.0, 30.0, 2.0)
    res = _run(_classical(tolerance_pct=0.01, signoff=SignOff(channel_tolerance_pct=tol)))
    assert res.converged and res.stop_reason == "converged"
    last, before = res.iterations[-1], res.iterations[-2]
    assert np.all(last.rms_error_pct < tol)
    assert not np.all(before.rms_error_pct < tol)
    assert last.signoff["rms"] == [True, True, True] and last.signoff["tolerance_pct"] == list(tol)
    assert before.signoff["rms"][2] is False and not before.signoff["held"]
    assert last.rms_error_pct[0] > 0.01                          # the common tolerance was not what stopped it
    assert res.converged_at == last.iteration


@pytest.mark.parametrize("criterion", ["damage", "peak"])
def test_damage_and_peak_bands_stop_the_campaign_when_they_hold_and_not_before(criterion):
    band = (0.9, 1.1)
    so = SignOff(damage_ratio_band=band) if criterion == "damage" else SignOff(peak_ratio_band=band)
    res = _run(_classical(tolerance_pct=100.0, signoff=so))        # the RMS criterion holds from k = 0
    assert res.converged and res.iterations[-1].iteration >= 1
    target = road_like_target(seconds=6.0)
    ratio = damage_ratio if criterion == "damage" else peak_ratio
    values = [ratio(r.response, target) for r in res.iterations]
    inside = [bool(np.all((v >= band[0]) & (v <= band[1]))) for v in values]
    assert inside[-1] and not any(inside[:-1]), values
    assert res.iterations[-1].signoff[criterion] == [True, True, True]
    np.testing.assert_allclose(res.iterations[-1].signoff[f"{criterion}_ratio"], values[-1], rtol=1e-12)
    assert all(r.signoff["rms"] == [True, True, True] for r in res.iterations)


def test_the_summary_says_which_criterion_held_per_iteration():
    so = SignOff(channel_tolerance_pct=(30.0, 30.0, 5.0), peak_ratio_band=(0.8, 1.25))
    res = _run(_classical(signoff=so))
    s = summary_dict(res, rig="linear", channel_names=["Fx", "Fy", "Fz"], parameters={}, target_source="test")
    assert s["signoff"]["criteria"]["peak_ratio_band"] == [0.8, 1.25]
    assert s["signoff"]["held"]["held"] is True
    assert [it["signoff"]["held"] for it in s["iterations"]] == [False] * (len(s["iterations"]) - 1) + [True]
    assert "damage" not in s["iterations"][-1]["signoff"]        # not a criterion here


def test_evaluate_peak_ratio_of_known_signals():
    t = np.linspace(0, 1, 200)[:, None] * np.ones((1, 2))
    target = np.sin(2 * np.pi * 3 * t)
    out = evaluate(SignOff(peak_ratio_band=(0.9, 1.1)), 5.0, target, target * np.array([1.05, 1.2]),
                   np.array([1.0, 1.0]))
    np.testing.assert_allclose(out["peak_ratio"], [1.05, 1.2])
    assert out["peak"] == [True, False] and out["rms"] == [True, True] and out["held"] is False


def test_bad_sign_off_settings_are_refused_in_one_line():
    with pytest.raises(SignOffError, match="damage_ratio_band"):
        SignOff(damage_ratio_band=(1.2, 1.5))
    with pytest.raises(CampaignError, match="channel_tolerance_pct: 2 values for 3 channels"):
        _run(_classical(signoff=SignOff(channel_tolerance_pct=(1.0, 1.0))))
    cases = {"channel_tolerance_pct": [1.0, 0.0], "damage_ratio_band": [0.5], "peak_ratio_band": [1.1, 2.0]}
    for name, value in cases.items():
        with pytest.raises(ParameterError, match=f"^parameter {name}: ") as exc:
            settings_from_values({name: value})
        assert "\n" not in str(exc.value)
    s = settings_from_values({"channel_tolerance_pct": [2, 2, 0.5], "damage_ratio_band": [0.5, 2]})
    assert s.config.signoff == SignOff(channel_tolerance_pct=(2.0, 2.0, 0.5), damage_ratio_band=(0.5, 2.0))
    assert settings_from_values({}).config.signoff == SignOff()
