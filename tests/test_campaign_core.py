"""The campaign runner on in-process rigs (no ROS)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import road_like_target
from ilc_drivefile.core.campaign import CampaignConfig, CampaignError, run_campaign
from rig_sim.core.published import benign_linear_rig


class BareRig:
    """A user's rig: only sample_rate and play(drive); no limits, no tags."""

    def __init__(self) -> None:
        self.inner = benign_linear_rig(noise_pct=0.0)
        self.sample_rate = self.inner.sample_rate
        self.calls = 0

    def play(self, drive):
        self.calls += 1
        return self.inner.play(drive)


def test_bare_rig_protocol_and_identification_rms():
    rig = BareRig()
    target = road_like_target(seconds=8.0)
    with pytest.raises(CampaignError, match="identification_rms"):
        run_campaign(rig, target, CampaignConfig(identification_s=16.0))
    res = run_campaign(rig, target, CampaignConfig(method="classical", identification_s=16.0,
                                                   identification_rms=[2000, 2000, 20], gain=1.0, max_iterations=3))
    assert res.converged, res.stop_reason
    assert rig.calls == res.total_playouts + 1
    lead = int(res.config.scales(rig.sample_rate).lead_s * rig.sample_rate)
    assert res.final_drive.shape == (target.shape[0] + 2 * lead, 3)   # as played: lead-in + target + lead-out
    assert np.all(res.final_drive[0] == 0) and np.all(res.final_drive[-1] == 0)


def test_classical_gain_half_halves_the_error_on_a_linear_rig():
    res = run_campaign(benign_linear_rig(), road_like_target(seconds=8.0),
                       CampaignConfig(method="classical", identification_s=32.0, gain=0.5, max_iterations=4,
                                      tolerance_pct=1e-3))
    e = np.array([r.max_rms_error_pct for r in res.iterations])
    ratios = e[1:] / e[:-1]
    assert np.all(np.abs(ratios - 0.5) < 0.03), ratios


def test_rig_failure_keeps_completed_iterations():
    class Tripping(BareRig):
        def play(self, drive):
            if self.calls == 3:
                raise RuntimeError("interlock on Fz_vert: response limit exceeded")
            return super().play(drive)

    res = run_campaign(Tripping(), road_like_target(seconds=8.0),
                       CampaignConfig(identification_s=16.0, identification_rms=[2000, 2000, 20], max_iterations=5,
                                      tolerance_pct=1e-3))
    assert res.failed and "interlock" in res.stop_reason
    assert [r.iteration for r in res.iterations] == [0, 1]


def test_bad_target_and_config_are_rejected_in_one_line():
    rig = benign_linear_rig()
    bad = road_like_target(seconds=4.0)
    bad[10, 1] = np.nan
    with pytest.raises(CampaignError, match="target: contains NaN"):
        run_campaign(rig, bad)
    with pytest.raises(CampaignError, match="method"):
        CampaignConfig(method="newton")
