"""The Python API checks the target against the rig's channels and sample rate before the first
playout: a wrong target is a CampaignError and the rig has played nothing."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ilc_drivefile.core.campaign import CampaignConfig, CampaignError, CampaignRunner, run_campaign
from ilc_drivefile.core.records import TimeHistory


class CountingRig:
    """The benign linear rig, counting what it is asked to play."""

    def __init__(self) -> None:
        from rig_sim.core.published import benign_linear_rig
        self.model = benign_linear_rig()
        m = self.model
        self.sample_rate, self.drive_limits = m.sample_rate, m.drive_limits
        self.drive_channels, self.response_channels = m.drive_channels, m.response_channels
        self.plays = 0

    def play(self, drive):
        self.plays += 1
        return self.model.play(drive)


def _history(rig: CountingRig, channels=None, sample_rate=None, seconds: float = 4.0) -> TimeHistory:
    from conftest import road_like_target
    data = road_like_target(seconds)
    names = tuple(channels or rig.response_channels)
    return TimeHistory(data=data[:, :len(names)], sample_rate=sample_rate or rig.sample_rate, channel_names=names,
                       units=("N",) * len(names), source="test target")


CFG = CampaignConfig(method="classical", identification_s=16.0, nfft=256, max_iterations=1)


def test_a_target_with_the_wrong_channel_count_plays_nothing():
    rig = CountingRig()
    target = _history(rig).data[:, :2]
    with pytest.raises(CampaignError, match=r"target: 2 channels, the rig has 3 response channels"):
        run_campaign(rig, target, CFG)
    assert rig.plays == 0


def test_a_time_history_at_another_sample_rate_plays_nothing():
    rig = CountingRig()
    with pytest.raises(CampaignError, match=r"target: sample_rate: .*512 Hz, the rig runs at 256 Hz"):
        run_campaign(rig, _history(rig, sample_rate=512.0), CFG)
    assert rig.plays == 0


def test_a_time_history_with_unknown_channel_names_plays_nothing():
    rig = CountingRig()
    names = [rig.response_channels[0], rig.response_channels[1], "Mz_steer"]
    with pytest.raises(CampaignError, match=r"target: channels: .*Mz_steer"):
        run_campaign(rig, _history(rig, channels=names), CFG)
    assert rig.plays == 0


def test_a_time_history_is_matched_to_the_rig_by_name():
    rig = CountingRig()
    th = _history(rig)
    order = [2, 0, 1]
    shuffled = replace(th, data=th.data[:, order], channel_names=tuple(th.channel_names[i] for i in order),
                       units=tuple(th.units[i] for i in order))
    runner = CampaignRunner(rig, shuffled, CFG)
    np.testing.assert_array_equal(runner.ctx.target, th.data)            # back in the rig's order
    result = run_campaign(CountingRig(), th, CFG)                         # a TimeHistory runs as its .data
    expected = run_campaign(CountingRig(), th.data, CFG)
    np.testing.assert_array_equal(result.final_drive, expected.final_drive)


def test_an_array_target_for_a_rig_without_channel_names_is_taken_as_it_is():
    rig = CountingRig()
    del rig.response_channels
    runner = CampaignRunner(rig, _history(CountingRig()).data, CFG)
    assert runner.ctx.target.shape[1] == 3 and rig.plays == 0
