"""No drive is ever played outside the rig's limits: steps are scaled back, or the campaign stops."""
from __future__ import annotations

import numpy as np

from conftest import road_like_target
from ilc_drivefile.core.campaign import CampaignConfig, Observer, run_campaign
from ilc_drivefile.core.campaign.limits import largest_scale
from rig_sim.core.published import benign_linear_rig


class Played(Observer):
    def __init__(self):
        self.drives, self.limited = [], []

    def playout_started(self, purpose, iteration, drive):
        self.drives.append((purpose, drive.copy()))

    def step_limited(self, purpose, iteration, limit, channel):
        self.limited.append((purpose, iteration, limit.kind, channel, limit.scale))


def test_largest_scale_is_the_exact_boundary():
    rng = np.random.default_rng(0)
    cur = rng.uniform(-0.5, 0.5, (100, 3))
    step = rng.standard_normal((100, 3))
    s, c, i = largest_scale(cur, step, np.ones(3))
    assert 0 < s < 1
    assert np.all(np.abs(cur + s * step) <= 1.0)
    assert np.abs(cur[i, c] + s * step[i, c]) > 0.999          # it binds where it says
    assert largest_scale(cur, 0.01 * step, np.ones(3))[0] == 1.0


def _needed_peaks():
    """What the linear rig's converged drive needs per channel on the test target."""
    target = road_like_target(seconds=6.0)
    cfg = CampaignConfig(method="classical", gain=1.0, identification_s=16.0, nfft=256, max_iterations=3)
    res = run_campaign(benign_linear_rig(noise_pct=0.0), target, cfg)
    return target, np.abs(res.final_drive).max(axis=0)


def test_tight_drive_limits_are_never_crossed_and_the_channel_is_reported():
    target, peaks = _needed_peaks()
    rig = benign_linear_rig(noise_pct=0.0)
    rig.drives[1].limit = 0.8 * peaks[1]                        # the lateral drive cannot reach the target
    obs = Played()
    cfg = CampaignConfig(method="classical", gain=1.0, identification_s=16.0, nfft=256, max_iterations=4,
                         identification_rms=[0.1 * p for p in peaks])
    res = run_campaign(rig, target, cfg, obs)                   # a trip would end it as a rig failure
    assert not res.failed, res.stop_reason
    for purpose, drive in obs.drives:
        assert np.all(np.abs(drive) <= rig.drive_limits), purpose
    assert obs.limited and all(lim[2] == "drive" and lim[3] == rig.drive_channels[1] for lim in obs.limited)
    assert not res.converged


def test_qnilc_steps_are_scaled_and_the_gains_follow():
    target, peaks = _needed_peaks()
    rig = benign_linear_rig(noise_pct=0.0)
    rig.drives[0].limit = 0.9 * peaks[0]
    obs = Played()
    cfg = CampaignConfig(identification_s=16.0, nfft=256, max_iterations=4,
                         identification_rms=[0.1 * p for p in peaks])
    res = run_campaign(rig, target, cfg, obs)
    assert not res.failed, res.stop_reason
    assert all(np.all(np.abs(d) <= rig.drive_limits) for _, d in obs.drives)
    assert obs.limited


def test_a_predicted_response_beyond_its_limit_scales_the_step():
    target, peaks = _needed_peaks()
    rig = benign_linear_rig(noise_pct=0.0)
    y_peak = np.abs(target).max(axis=0)
    rig.responses[2].limit = 0.7 * y_peak[2]                   # the rig would trip reaching the target
    obs = Played()
    cfg = CampaignConfig(method="classical", gain=1.0, identification_s=16.0, nfft=256, max_iterations=4,
                         identification_rms=[0.1 * p for p in peaks])
    res = run_campaign(rig, target, cfg, obs)
    assert not res.failed, res.stop_reason                    # no interlock trip
    assert any(lim[2] == "response" and lim[3] == rig.response_channels[2] for lim in obs.limited)


def test_a_step_the_limits_reduce_to_nothing_stops_the_campaign():
    target, peaks = _needed_peaks()
    rig = benign_linear_rig(noise_pct=0.0)
    rig.drives[2].limit = 0.005 * peaks[2]
    cfg = CampaignConfig(method="classical", identification_s=16.0, nfft=256, max_iterations=4,
                         identification_rms=[0.1 * p for p in peaks[:2]] + [0.001 * peaks[2]])
    res = run_campaign(rig, target, cfg)
    assert not res.failed and not res.converged
    assert res.stop_reason.startswith("limit:") and rig.drive_channels[2] in res.stop_reason
