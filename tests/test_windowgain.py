"""Window gains (ilc_drivefile.core.campaign.windowgain): the nonlinearity index separates linear
from nonlinear answers; a window where the step overshot is asked for less next time, one where
it fell short for more; a channel that wanted a smaller step than the pooled gain gets its own
ratio where two pairs agree; the default uses them only on a rig its first step showed nonlinear,
where they speed up the late steps; a campaign with them resumes from any checkpoint."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ilc_drivefile.core.campaign import (DEFAULT_PRESET, QNILC_PRESETS, CampaignConfig, CampaignError, identify,
                                         load_state, run_campaign)
from ilc_drivefile.core.campaign.windowgain import (band_sums, channel_gains, nonlinearity_index, window_gains,
                                                    window_sums)
from ilc_drivefile.core.ilc import apply_lines, scale_bands
from ilc_drivefile.core.stepgains import band_lines

FS = 256.0
WINDOW = 128

#: the default without the first step's shape correction (the rules below were measured so)
_NO_SHAPE = replace(QNILC_PRESETS[DEFAULT_PRESET], initial_shape=0.0)


def _road(n=8192, channels=2, seed=0):
    rng = np.random.default_rng(seed)
    spec = np.fft.rfft(rng.standard_normal((n, channels)), axis=0)
    f = np.fft.rfftfreq(n, 1 / FS)
    spec[(f < 0.5) | (f > 40.0)] = 0.0
    return np.fft.irfft(spec / np.sqrt(1 + (f[:, None] / 5.0) ** 2), n=n, axis=0)


def test_the_nonlinearity_index_is_zero_for_band_wise_multiples_and_large_for_a_hardening_answer():
    y0 = _road()
    n = y0.shape[0]
    bands = band_lines(n, FS, [0.0, 1.0, 3.0, 8.0, 16.0, 50.0])
    spec = np.fft.rfft(y0, axis=0)
    gains = np.array([9.0, 8.5 * np.exp(0.3j), 7.0 * np.exp(-0.5j), 9.5, 10.0])      # a complex gain per band
    per_line = np.where(bands >= 0, gains[np.clip(bands, 0, None)], 1.0)
    linear = np.fft.irfft(spec * per_line[:, None], n=n, axis=0)
    def index(a, b):
        return nonlinearity_index(np.fft.rfft(a, axis=0), np.fft.rfft(b, axis=0), bands)
    assert np.all(index(y0, linear) < 1e-6)                                       # (the square root of rounding)
    noisy = linear + 0.005 * linear.std(axis=0) * np.random.default_rng(1).standard_normal(linear.shape)
    assert np.all(index(y0, noisy) < 0.01)
    y1 = 10.0 * y0
    y1[:, 1] += 4.0 * y1[:, 1] ** 3 / np.max(np.abs(y1[:, 1])) ** 2                 # channel 1 hardens at level
    index = index(y0, y1)
    assert index[0] < 1e-6 and index[1] > 0.1, index


def test_a_window_that_overshot_is_asked_for_less_one_that_fell_short_for_more():
    e = _road(n=40 * WINDOW)
    dy = 0.8 * e.copy()                                         # the step removed 80 % everywhere ...
    dy[10 * WINDOW:11 * WINDOW, 0] *= 1.6                       # ... except: overshot in window 10
    dy[25 * WINDOW:26 * WINDOW, 0] *= 0.6                       # and fell short in window 25
    gains = window_gains(*window_sums(e, dy, WINDOW)[:2], lo=0.5, hi=2.0)
    assert gains.shape == (40, 2)
    np.testing.assert_allclose(gains[:, 1], 1.0, atol=1e-9)     # the other channel: as the channel's own gain
    # the short window answered less, so its ratio is trusted less (weight <dy,dy>_w / (<dy,dy>_w + mean))
    assert gains[10, 0] < 0.8 and gains[25, 0] > 1.1, (gains[10, 0], gains[25, 0])
    rest = np.delete(gains[:, 0], [10, 25])
    assert np.all(np.abs(rest - 1.0) < 0.05), rest
    assert np.all((gains >= 0.5) & (gains <= 2.0))


def test_quiet_windows_and_channels_that_did_not_descend_keep_their_error():
    e = _road(n=40 * WINDOW)
    dy = 0.8 * e.copy()
    dy[5 * WINDOW:6 * WINDOW, 0] = 1e-6 * e[5 * WINDOW:6 * WINDOW, 0]   # almost no response change there
    dy[:, 1] = -dy[:, 1]                                                  # the step went the wrong way
    gains = window_gains(*window_sums(e, dy, WINDOW)[:2])
    assert gains[5, 0] == pytest.approx(1.0, abs=1e-6)
    assert np.all(gains[:, 1] == 1.0)
    assert window_gains(np.zeros((0, 2)), np.zeros((0, 2))).shape == (0, 2)


def test_window_sums_also_give_the_error_power():
    e, dy = _road(n=10 * WINDOW), 0.5 * _road(n=10 * WINDOW, seed=3)
    cross, change, power = window_sums(e, dy, WINDOW)
    np.testing.assert_allclose(cross.sum(axis=0), np.einsum("ij,ij->j", e, dy))
    np.testing.assert_allclose(change.sum(axis=0), np.einsum("ij,ij->j", dy, dy))
    np.testing.assert_allclose(power.sum(axis=0), np.einsum("ij,ij->j", e, e))


def _channel_sums(step):
    """<e, dy>, <dy, dy>, <e, e> of three channels whose response change is ``step[c]`` x e_c."""
    e = _road(n=20 * WINDOW, channels=3, seed=5)
    dy = e * np.asarray(step)[None, :]
    return np.einsum("ij,ij->j", e, dy), np.einsum("ij,ij->j", dy, dy), np.einsum("ij,ij->j", e, e)


def test_a_channel_that_wanted_a_smaller_step_than_the_pooled_gain_gets_one():
    """Channel 2 answered 1.6x what the others did (a hardening vertical channel): it wanted a
    gain 1/1.6 of theirs; the pooled gain sits between, so its ratio is below 1 and theirs above."""
    w = np.ones(3)
    scale, ratio = channel_gains(*_channel_sums([1.0, 1.0, 1.6]), w, None)
    np.testing.assert_array_equal(scale, ratio)                    # the first pair's ratio is used as it is
    assert ratio[2] < 0.85 and np.all(ratio[:2] > 1.2), ratio
    beta = 1.0 / np.array([1.0, 1.0, 1.6])
    cross, change, _ = _channel_sums([1.0, 1.0, 1.6])
    np.testing.assert_allclose(ratio, beta / (cross.sum() / change.sum()))
    # equal answers: the channels wanted the pooled gain
    np.testing.assert_allclose(channel_gains(*_channel_sums([0.8, 0.8, 0.8]), w, None)[0], 1.0)
    # weights: with channel 2 weighted up the pooled gain moves towards its own
    assert channel_gains(*_channel_sums([1.0, 1.0, 1.6]), np.array([1.0, 1.0, 3.0]), None)[1][2] > ratio[2]


def test_a_ratio_is_used_only_where_the_last_two_pairs_agree_clipped_and_where_the_step_was_coherent():
    w = np.ones(3)
    sums = _channel_sums([1.0, 1.0, 1.6])
    _, first = channel_gains(*sums, w, None)
    scale, _ = channel_gains(*sums, w, first)                      # the same side of 1: used
    np.testing.assert_allclose(scale, first)
    flipped = np.array([0.9, 0.9, 1.3])                           # every channel on the other side last time
    np.testing.assert_array_equal(channel_gains(*sums, w, flipped)[0], 1.0)
    assert np.all(channel_gains(*sums, w, np.ones(2))[0] == 1.0)   # a previous ratio of another rig: none
    clipped = channel_gains(*_channel_sums([1.0, 1.0, 4.0]), w, None, lo=0.8, hi=1.25)[0]
    np.testing.assert_array_equal(clipped, [1.25, 1.25, 0.8])
    cross, change, power = sums
    noisy = power.copy()
    noisy[2] *= 4.0                                                 # coherence 0.25: its change is not along e
    np.testing.assert_allclose(channel_gains(cross, change, noisy, w, None, min_coherence=0.5)[0][2], 1.0)
    wrong_way = cross.copy()
    wrong_way[1] = -wrong_way[1]                                    # the step went the wrong way in channel 1
    assert channel_gains(wrong_way, change, power, w, None)[0][1] == 1.0
    assert np.all(channel_gains(-cross, change, power, w, None)[0] == 1.0)   # no descent pooled: none


def test_band_sums_are_the_band_wise_inner_products_and_channel_gains_take_them_per_band():
    e, dy = _road(n=4096, channels=2), _road(n=4096, channels=2, seed=4)
    bands = band_lines(4096, FS, [0.0, 1.0, 3.0, 8.0, 16.0, 50.0])
    E, D = np.fft.rfft(e, axis=0), np.fft.rfft(dy, axis=0)
    cross, change, power = band_sums(E, D, bands)
    assert cross.shape == (5, 2)
    sel = bands == 2
    np.testing.assert_allclose(cross[2], np.real(np.sum(D[sel].conj() * E[sel], axis=0)))
    np.testing.assert_allclose(change[2], np.sum(np.abs(D[sel]) ** 2, axis=0))
    np.testing.assert_allclose(power[2], np.sum(np.abs(E[sel]) ** 2, axis=0))
    # per band, as per channel: a band where channel 1 answered twice as much wants half the gain there
    cross, change, power = (np.ones((2, 2)) for _ in range(3))
    cross[1, 1], change[1, 1], power[1, 1] = 2.0, 4.0, 1.0
    _, ratio = channel_gains(cross, change, power, np.ones(2), None)
    np.testing.assert_allclose(ratio[0], 1.0)
    np.testing.assert_allclose(ratio[1], [5 / 3, 5 / 6])      # gains 1 and 1/2 against the pooled 3/5
    # ones as the previous ratio: nothing is used on the first pair (the band channel gains' rule)
    assert np.all(channel_gains(cross, change, power, np.ones(2), np.ones((2, 2)))[0] == 1.0)


@pytest.mark.parametrize("complex_gain", [True, False])
def test_the_gain_measurement_returns_the_band_sums_of_the_spectra_it_took(complex_gain):
    """gains_from_pair(..., band_channel_sums=[]) gives band_sums of e's and dy's spectra (real and
    complex band gains, e as a record or made a channel group at a time), and the same gains."""
    from ilc_drivefile.core.ilc import TrackingError
    from ilc_drivefile.core.stepgains import gains_from_pair
    channels = 5                                       # more than one channel group
    e, dy = _road(n=4096, channels=channels), _road(n=4096, channels=channels, seed=4)
    bands = band_lines(4096, FS, [0.0, 1.0, 3.0, 8.0, 16.0, 50.0])
    lines = int(np.flatnonzero(bands >= 0)[-1]) + 1
    expected = band_sums(np.fft.rfft(e, axis=0)[:lines], np.fft.rfft(dy, axis=0)[:lines], bands)
    weights = np.linspace(0.5, 2.0, channels)
    for error in (e, TrackingError(e, slice(0, e.shape[0]), np.zeros_like(e))):
        sums: list = []
        got = gains_from_pair(error, dy, np.ones(5), weights, mode="band", band_index=bands,
                              complex_gain=complex_gain, band_channel_sums=sums)
        plain = gains_from_pair(error, dy, np.ones(5), weights, mode="band", band_index=bands,
                                complex_gain=complex_gain)
        np.testing.assert_array_equal(got, plain)
        assert len(sums) == 3 and sums[0].shape == (5, channels)
        for a, b in zip(sums, expected):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-9 * np.abs(b).max())


def test_a_band_scale_scales_the_error_spectrum_before_z_band_by_band_and_channel_by_channel():
    n = 2048
    rng = np.random.default_rng(3)
    lines = (rng.standard_normal((400, 2, 2)) + 1j * rng.standard_normal((400, 2, 2)))
    e = _road(n=n, channels=2)
    bands = band_lines(n, FS, [0.0, 1.0, 3.0, 8.0, 16.0, 50.0])
    scale = np.array([[1.0, 1.0], [0.5, 1.0], [1.0, 2.0], [1.0, 1.0], [0.7, 1.3]])
    spec = np.fft.rfft(e, axis=0)
    scale_bands(spec, bands, scale)
    per_line = np.where(bands[:, None] >= 0, scale[np.clip(bands, 0, None)], 1.0)
    np.testing.assert_allclose(spec, np.fft.rfft(e, axis=0) * per_line)
    prefiltered = np.fft.irfft(np.fft.rfft(e, axis=0) * per_line, n=n, axis=0)
    np.testing.assert_allclose(apply_lines(lines, e, (bands, scale)), apply_lines(lines, prefiltered), atol=1e-9)


def test_band_channel_gains_save_a_playout_on_the_bump_stop_at_seed_1():
    """bump-stop, identification seed 1, rig noise seed 2: 7 playouts without the band channel
    gains, 6 with them (classical 0.625: 10). Measured, as when they came in, without the first
    step's shape correction (``initial_shape`` 0; with it both need 7)."""
    from ilc_drivefile.core.targets import default_target_for
    from rig_sim.core.zoo import make_zoo_rig
    assert QNILC_PRESETS[DEFAULT_PRESET].band_channel_gains is True
    base = CampaignConfig(max_iterations=8, seed=1, qnilc=_NO_SHAPE)
    without = replace(base, qnilc=replace(_NO_SHAPE, band_channel_gains=False))
    target = default_target_for(make_zoo_rig("bump-stop").response_channels).data
    est = identify(make_zoo_rig("bump-stop", seed=1), base)
    out = []
    for cfg in (base, without):
        res = run_campaign(make_zoo_rig("bump-stop", seed=2), target, cfg, estimate=est)
        out.append(next((r.playouts_total for r in res.iterations if r.max_rms_error_pct < 1.0), None))
    assert out[0] is not None and out[1] is not None and out[0] < out[1], out


def test_the_options_are_checked():
    for bad in ({"window_gain_s": 0.0}, {"window_gain_range": (0.0, 2.0)}, {"window_gain_range": (0.5, 0.9)},
                {"nonlinearity_threshold": 1.5}, {"nonlinearity_threshold": float("nan")},
                {"channel_gain_range": (0.5, 0.8)}, {"channel_gain_range": (-1.0, 2.0)},
                {"channel_coherence": 1.2}, {"channel_coherence": float("nan")}):
        with pytest.raises(CampaignError, match=next(iter(bad))):
            replace(QNILC_PRESETS[DEFAULT_PRESET], **bad)


def _zoo(name):
    from rig_sim.core.zoo import make_zoo_rig
    return lambda seed, **kw: make_zoo_rig(name, seed=seed, **kw)


def _trajectories(make_rig, configs, iterations=5):
    from ilc_drivefile.core.targets import default_target_for
    target = default_target_for(make_rig(0).response_channels).data
    est = identify(make_rig(0), configs[0])
    return [[r.max_rms_error_pct for r in run_campaign(make_rig(1), target, cfg, estimate=est).iterations]
            for cfg in configs]


def test_on_a_linear_rig_the_default_never_uses_window_gains():
    """The resonance rig (a zeta = 0.01 mode, whose ringing makes window ratios vary although nothing
    varies in time): the first step reads it linear, so the default is what it was without them."""
    assert QNILC_PRESETS[DEFAULT_PRESET].window_gains is True
    base = CampaignConfig(max_iterations=5, seed=0)
    without = replace(base, qnilc=replace(QNILC_PRESETS[DEFAULT_PRESET], window_gains=False))
    mine, other = _trajectories(_zoo("resonance"), [base, without])
    assert mine == other


def test_on_the_corner_window_gains_speed_up_the_late_steps():
    """The default corner at seed 0: with window gains the worst channel (Fz) at k = 3 is 2.42 %
    against 2.90 % without, and 1 % comes at k = 4 (5 playouts) instead of k = 5 (without the
    first step's shape correction, as when they came in; with it both need 5)."""
    from conftest import playouts_to_tolerance
    base = CampaignConfig(max_iterations=6, seed=0, qnilc=_NO_SHAPE)
    without = replace(base, qnilc=replace(_NO_SHAPE, window_gains=False))
    mine, other = _trajectories(_zoo("corner"), [base, without])
    assert mine[3] < 0.9 * other[3], (mine, other)
    p_mine, p_without = playouts_to_tolerance(_zoo("corner"), [base, without])
    assert p_mine is not None and p_without is not None and p_mine < p_without, (p_mine, p_without)


def test_on_the_hardening_rigs_channel_gains_save_a_playout():
    """bump-stop and reference (seed 0): the vertical channel hardens at target level and wants a
    smaller step than the horizontal ones; with its own ratio 1 % comes a playout sooner (7 -> 6;
    classical 0.625: 10; without the first step's shape correction, as when they came in)."""
    from conftest import playouts_to_tolerance
    assert QNILC_PRESETS[DEFAULT_PRESET].channel_gains is True
    base = CampaignConfig(max_iterations=8, seed=0, qnilc=_NO_SHAPE)
    without = replace(base, qnilc=replace(_NO_SHAPE, channel_gains=False))
    for rig in ("bump-stop", "reference"):
        mine, other = playouts_to_tolerance(_zoo(rig), [base, without])
        assert mine is not None and other is not None and mine < other, (rig, mine, other)


def test_a_campaign_with_window_gains_resumes_from_any_checkpoint_as_the_uninterrupted_one(tmp_path):
    from conftest import assert_resumes_as_uninterrupted
    from test_campaign_state import Checkpoints
    from ilc_drivefile.core.targets import default_target_for
    make = _zoo("corner")
    target = default_target_for(make(0).response_channels).data
    cfg = CampaignConfig(identification_s=16.0, nfft=256, max_iterations=4, seed=0)
    saver = Checkpoints(tmp_path, cfg)
    whole = run_campaign(make(1, noise_pct=0.0), target, cfg, saver)
    memories = [load_state(p)[0].memory for p in saver.paths]
    assert any(m.window_gain is not None and np.any(m.window_gain != 1.0) for m in memories)   # in force
    assert any(m.nonlinearity is not None and np.max(m.nonlinearity) > 0.1 for m in memories)
    assert any(m.channel_ratio is not None and np.any(m.channel_ratio != 1.0) for m in memories)
    assert any(m.band_channel_gain is not None for m in memories)
    assert_resumes_as_uninterrupted(lambda: make(1, noise_pct=0.0), target, saver.paths[2:-1], whole)
