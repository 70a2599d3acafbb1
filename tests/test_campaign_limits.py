"""No drive is ever played outside the rig's limits: a step is projected onto them where and on the
channels where it binds (smooth, band-limited bumps), a predicted response limit is kept through Z,
and the campaign goes on converging everything else and says what the limits leave."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import road_like_target
from ilc_drivefile.core.campaign import CampaignConfig, Observer, run_campaign
from ilc_drivefile.core.campaign.limits import band_kernel, largest_scale, project_channels
from rig_sim.core.published import benign_linear_rig


class Played(Observer):
    def __init__(self):
        self.drives, self.limited = [], []

    def playout_started(self, purpose, iteration, drive):
        self.drives.append((purpose, drive.copy()))

    def step_limited(self, purpose, iteration, limit, channel):
        self.limited.append((purpose, iteration, limit.kind, channel, limit.scale, limit.samples))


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


def test_a_limit_that_binds_on_a_few_samples_ends_no_worse_than_the_converged_drive_clipped():
    """The lateral drive limited to the 99.5 % quantile of what the converged drive needs: every
    drive played stays inside, the campaign ends below the unconstrained converged drive clipped to
    the limit by hand in every channel (the free ones far below: their drives do not chase the
    limited response's error), and the result names the channel and the share of the error the
    limit holds."""
    target, peaks = _needed_peaks()
    free = run_campaign(benign_linear_rig(noise_pct=0.0), target,
                        CampaignConfig(method="classical", gain=1.0, identification_s=16.0, nfft=256, max_iterations=3))
    u = free.final_drive
    rig = benign_linear_rig(noise_pct=0.0)
    rig.drives[1].limit = float(np.quantile(np.abs(u[:, 1]), 0.995))
    clipped = np.clip(u, -rig.drive_limits * (1 - 1e-6), rig.drive_limits * (1 - 1e-6))
    from ilc_drivefile.core.campaign.context import make_context
    cfg = CampaignConfig(identification_s=16.0, nfft=256, max_iterations=6, identification_rms=[0.1 * p for p in peaks])
    by_hand = make_context(target, cfg, rig.sample_rate).rms_error_pct(benign_linear_rig(noise_pct=0.0).play(clipped))
    obs = Played()
    res = run_campaign(rig, target, cfg, obs)
    assert not res.failed, res.stop_reason
    assert all(np.all(np.abs(d) <= rig.drive_limits) for _, d in obs.drives)
    final = res.iterations[-1].rms_error_pct
    assert np.all(final <= by_hand), (final, by_hand)                 # measured 0.011 / 1.068 / 0.004 against 0.098 / 1.141 / 0.150
    assert res.limits["binding"] and rig.drive_channels[1] in res.limits["channels_at_limit"]
    assert obs.limited and all(lim[2] == "drive" and lim[3] == rig.drive_channels[1] for lim in obs.limited)


def test_the_projection_is_exact_local_and_smooth():
    """A band-limited drive beyond its limit on a few short runs: afterwards inside on every sample,
    equal to the proposal away from the runs, and the correction's energy below the band's edge."""
    fs, f_hi, n = 1024.0, 50.0, 32768
    rng = np.random.default_rng(4)
    spec = np.fft.rfft(rng.standard_normal((n, 2)), axis=0)
    f = np.fft.rfftfreq(n, 1 / fs)
    x = np.fft.irfft(spec * (f < 20.0)[:, None], n=n, axis=0)
    x /= x.std(axis=0)
    limit = np.quantile(np.abs(x[:, 0]), 0.995)                             # binds on 0.5 % of channel 0
    limits = np.array([limit, 10.0])
    flank = int(np.ceil(8 * fs / f_hi))
    taper = np.ones(n)
    taper[[0, -1]] = 0.0
    y, counts = project_channels(x, limits, taper, band_kernel(fs, f_hi))
    assert np.all(np.abs(y) <= limits) and set(counts) == {0} and counts[0] == np.count_nonzero(np.abs(x[:, 0]) > limit)
    np.testing.assert_array_equal(y[:, 1], x[:, 1])                          # a channel that does not bind: as is
    changed = np.flatnonzero(y[:, 0] != x[:, 0])
    beyond = np.flatnonzero(np.abs(x[:, 0]) > limit)
    assert np.all(np.min(np.abs(changed[:, None] - beyond[None, :]), axis=1) <= flank * 3)   # only near the runs
    corr = np.fft.rfft(x[:, 0] - y[:, 0])
    clip = np.fft.rfft(x[:, 0] - np.clip(x[:, 0], -limit, limit))
    def above(spec, f0):
        return np.sum(np.abs(spec[f > f0]) ** 2) / np.sum(np.abs(spec) ** 2)
    assert above(corr, 2.5 * f_hi) < 1e-4 and above(corr, 2.5 * f_hi) < 0.1 * above(clip, 2.5 * f_hi), (
        above(corr, 2.5 * f_hi), above(clip, 2.5 * f_hi))                    # less splatter than a clip's
    assert np.max(np.abs(x[:, 0] - y[:, 0])) <= np.max(np.abs(x[:, 0])) - limit * (1 - 1e-5)   # no more than the excess
