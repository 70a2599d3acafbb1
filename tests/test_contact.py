"""Contact windows (ilc_drivefile.core.campaign.contact): found where a few windows of a channel
answered far more than predicted, nowhere else; and on a rig with a stiff rebound stop reached at
target level the default's scaling of the error there saves playouts, checkpoints included."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ilc_drivefile.core.campaign import DEFAULT_PRESET, QNILC_PRESETS, CampaignConfig, load_state, run_campaign
from ilc_drivefile.core.campaign.contact import contact_scale, scale_samples, window_length, window_sums

WINDOW = 32


def _pair(rng, windows=100, channels=2, factor=1.0, hot=(), hot_factor=4.0, noise=0.0):
    """A predicted change p (smooth, every window alike) and dy = factor p (+ noise), and
    ``hot_factor`` times that in the windows ``hot`` of channel 0."""
    n = windows * WINDOW
    t = np.arange(n)
    p = np.stack([np.sin(2 * np.pi * t / 50.0 + c) + 0.5 * np.sin(2 * np.pi * t / 13.0) for c in range(channels)], axis=1)
    p[:, 0] *= 1.0 + 0.5 * np.sin(2 * np.pi * t / n)          # some windows carry more than others
    dy = factor * p.copy()
    for w in hot:
        dy[w * WINDOW:(w + 1) * WINDOW, 0] *= hot_factor
    return dy + noise * rng.standard_normal(dy.shape), p


def test_a_few_windows_that_answered_far_more_than_predicted_are_scaled_down_by_that_factor():
    rng = np.random.default_rng(0)
    hot = (10, 11, 30, 45)                                      # windows where channel 0's p is above its mean
    dy, p = _pair(rng, hot=hot, hot_factor=4.0, factor=1.1)
    scale = contact_scale(*window_sums(dy, p, WINDOW))
    assert scale.shape == (100, 2)
    assert np.all(scale[:, 1] == 1.0)                           # the other channel is as predicted
    found = np.flatnonzero(scale[:, 0] < 1.0)
    assert set(found) == set(hot)
    # relative to the channel's own ratio (which the hot windows raise a little), about 1/4
    assert np.all((scale[found, 0] > 0.2) & (scale[found, 0] < 0.3)), scale[found, 0]


@pytest.mark.parametrize("case", ["as predicted", "uniformly larger", "widespread", "noise floor", "weak"])
def test_no_window_is_scaled_without_clear_local_evidence(case):
    rng = np.random.default_rng(1)
    if case == "as predicted":
        dy, p = _pair(rng, noise=0.05)
    elif case == "uniformly larger":                          # a gain error: the band gains' job
        dy, p = _pair(rng, factor=3.0, noise=0.05)
    elif case == "widespread":                                # 30 % of the windows: not a few contacts
        dy, p = _pair(rng, hot=tuple(range(0, 100, 3)), hot_factor=4.0)
    elif case == "noise floor":                               # the response change is mostly noise
        dy, p = _pair(rng, hot=(10,), hot_factor=4.0, noise=3.0)
    else:                                                     # 1.3x in a few windows: below the threshold
        dy, p = _pair(rng, hot=(10, 30), hot_factor=1.3)
    scale = contact_scale(*window_sums(dy, p, WINDOW))
    assert np.all(scale == 1.0), np.flatnonzero(scale != 1.0)


def test_the_scale_is_bounded_and_interpolated_between_window_centres():
    rng = np.random.default_rng(2)
    dy, p = _pair(rng, hot=(30,), hot_factor=100.0)
    scale = contact_scale(*window_sums(dy, p, WINDOW), max_scale=8.0)
    assert scale[30, 0] == pytest.approx(1 / 8)
    per_sample = scale_samples(scale, dy.shape[0], WINDOW)
    assert per_sample.shape == dy.shape
    assert per_sample[30 * WINDOW + WINDOW // 2, 0] == pytest.approx(1 / 8)
    assert per_sample[29 * WINDOW + WINDOW // 2, 0] == 1.0 and per_sample[31 * WINDOW + WINDOW // 2, 0] == 1.0
    assert per_sample[30 * WINDOW, 0] == pytest.approx((1 + 1 / 8) / 2)      # halfway between two centres
    assert np.all(per_sample[:, 1] == 1.0)
    assert window_length(0.125, 256.0) == 32 and window_length(0.001, 256.0) == 4


def test_the_options_are_checked():
    from ilc_drivefile.core.campaign import CampaignError
    for bad in ({"contact_window_s": 0.0}, {"contact_window_s": float("nan")}, {"contact_threshold": 1.0}):
        with pytest.raises(CampaignError, match=next(iter(bad))):
            replace(QNILC_PRESETS[DEFAULT_PRESET], **bad)


def _rebound_rig(seed, noise_pct=0.01):
    from rig_sim.core.suspension import SuspensionRig
    return SuspensionRig(noise_pct=noise_pct, seed=seed, params={"rebound_gap": 0.025})


def test_on_a_stiff_rebound_stop_the_default_scales_the_contacts_and_beats_classical():
    """The corner's rebound stop (2e7 N/m^2) at 25 mm instead of 80 mm: a few impacts carry the
    vertical error after the first step. Without the contact windows the default needed 13
    playouts against classical 0.625's 10 (the best fixed gain here); with them 9 (measured, as
    when they came in, without the first step's shape correction; with it the default needs 10,
    one step rejected late in the crawl: as many as classical, docs/convergence.md)."""
    from conftest import playouts_to_tolerance
    base = CampaignConfig(max_iterations=12, seed=0)
    assert QNILC_PRESETS[DEFAULT_PRESET].contact_scaling is True
    no_shape = replace(QNILC_PRESETS[DEFAULT_PRESET], initial_shape=0.0)
    p_default, p_mine, p_without, p_classical = playouts_to_tolerance(
        _rebound_rig, [base, replace(base, qnilc=no_shape),
                       replace(base, qnilc=replace(no_shape, contact_scaling=False)),
                       replace(base, method="classical", gain=0.625)])
    assert p_mine is not None and p_classical is not None and p_default is not None
    assert p_mine < p_classical, (p_mine, p_classical)
    assert p_default <= p_classical, (p_default, p_classical)
    assert p_without is None or p_without > p_mine, (p_without, p_mine)


def test_a_campaign_with_contact_windows_resumes_from_any_checkpoint_as_the_uninterrupted_one(tmp_path):
    from conftest import assert_resumes_as_uninterrupted
    from test_campaign_state import Checkpoints
    from ilc_drivefile.core.targets import default_target_for
    target = default_target_for(_rebound_rig(0).response_channels).data
    cfg = CampaignConfig(identification_s=16.0, nfft=256, max_iterations=3, seed=0)
    saver = Checkpoints(tmp_path, cfg)
    whole = run_campaign(_rebound_rig(1, noise_pct=0.0), target, cfg, saver)
    scales = [load_state(p)[0].memory.contact_scale for p in saver.paths]
    assert any(s is not None and np.any(s < 1.0) for s in scales)          # the windows were in force
    assert_resumes_as_uninterrupted(lambda: _rebound_rig(1, noise_pct=0.0), target, saver.paths[2:-1], whole)
