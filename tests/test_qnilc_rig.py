"""QNILC on the default (nonlinear) rig: the safeguard keeps the error monotonic, and the
fast variants reach the tolerance within the paper's five iterations."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ilc_drivefile.core.campaign import QNILC_PRESETS, CampaignConfig, identify, run_campaign
from ilc_drivefile.core.targets import default_target
from rig_sim.core.registry import DEFAULT_RIG, make_rig


@pytest.fixture(scope="module")
def shared():
    target = default_target()
    rig = make_rig(DEFAULT_RIG, seed=0)
    cfg = CampaignConfig(method="qnilc", max_iterations=8)
    return target, cfg, identify(rig, cfg)


def _total(target, response):
    w = 1.0 / np.sqrt(np.mean(target ** 2, axis=0))
    return float(np.sum(((target - response) * w) ** 2))


@pytest.mark.parametrize("variant", ["paper", "safe", "adaptive", "fast"])
def test_safeguard_keeps_the_error_monotonic_on_the_nonlinear_rig(shared, variant):
    target, cfg, est = shared
    res = run_campaign(make_rig(DEFAULT_RIG, seed=1), target.data,
                       replace(cfg, qnilc=QNILC_PRESETS[variant]), estimate=est, keep_histories=True)
    assert not res.failed, res.stop_reason
    totals = [_total(target.data, r.response) for r in res.iterations]
    assert len(totals) >= 3
    assert all(b <= a for a, b in zip(totals, totals[1:])), totals


class MisleadingEstimates:
    """A rig whose estimating playouts from iteration 3 on under-report the response change by
    60 %, so that the gain of eq 26 comes out about 2.5 times too high."""

    def __init__(self, rig) -> None:
        self.rig = rig
        self.sample_rate = rig.sample_rate
        self.drive_limits = rig.drive_limits
        self.drive_channels = rig.drive_channels
        self.last = None

    def play(self, drive, purpose="", iteration=-1):
        y = self.rig.play(drive)
        if purpose == "estimating" and iteration >= 3 and self.last is not None:
            return self.last + 0.4 * (y - self.last)
        self.last = y
        return y


@pytest.mark.parametrize("safeguard", [True, False])
def test_the_safeguard_rejects_steps_that_increase_the_error(shared, safeguard):
    target, cfg, est = shared
    safe = QNILC_PRESETS["safe"]
    cfg = replace(cfg, qnilc=replace(safe, safeguard=replace(safe.safeguard, enabled=safeguard),
                                     gains=replace(safe.gains, max_gain=4.0)), max_iterations=5)
    res = run_campaign(MisleadingEstimates(make_rig(DEFAULT_RIG, seed=1)), target.data, cfg, estimate=est,
                       keep_histories=True)
    totals = [_total(target.data, r.response) for r in res.iterations]
    increases = sum(b > a for a, b in zip(totals, totals[1:]))
    if safeguard:
        assert increases == 0, totals
        assert res.playouts["rejected"] >= 1
    else:
        assert increases >= 1, totals        # what the safeguard prevents
        assert res.playouts["rejected"] == 0


@pytest.mark.parametrize("variant", ["adaptive", "fast"])
def test_fast_variants_reach_tolerance_within_five_iterations(shared, variant):
    target, cfg, est = shared
    res = run_campaign(make_rig(DEFAULT_RIG, seed=1), target.data, replace(cfg, qnilc=QNILC_PRESETS[variant]),
                       estimate=est)
    assert res.converged, [r.rms_error_pct.round(2).tolist() for r in res.iterations]
    assert res.iterations[-1].iteration <= 5
    assert res.total_playouts <= 7
