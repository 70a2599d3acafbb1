"""The first step's shape correction (``initial_shape``): the initial playout's shape error e_s."""
from dataclasses import replace

import numpy as np
import pytest

from ilc_drivefile.core.campaign import (DEFAULT_PRESET, QNILC_PRESETS, CampaignConfig, CampaignError, identify,
                                         run_campaign)
from ilc_drivefile.core.campaign.windowgain import nonlinearity_index
from ilc_drivefile.core.initialshape import noise_power_per_line, shape_error_lines
from ilc_drivefile.core.spectra import line_power
from ilc_drivefile.core.stepgains import apply_gains, band_lines

FS, N, LEVEL = 256.0, 8192, 0.1
EDGES = [0.0, 1.0, 3.0, 8.0, 16.0, 50.0]


def _bands():
    return band_lines(N, FS, EDGES)


def _shape(target, y0, gains=None, bands=None):
    """shape_error_lines on records, its spectra and powers made as the strategy makes them."""
    bands = _bands() if bands is None else bands
    used = np.flatnonzero(bands >= 0)
    lines = int(used[-1]) + 1
    r, y = np.fft.rfft(target, axis=0)[:lines], np.fft.rfft(y0, axis=0)[:lines]
    noise = noise_power_per_line(np.sum(np.abs(y) ** 2, axis=0), line_power(y0), y0.shape[0], lines)
    return shape_error_lines(r, y, LEVEL, GAINS if gains is None else gains, bands, noise, line_power(target))


def _in_band(rng, m=3, scale=(800.0, 900.0, 1500.0)):
    """A record with content on the bands' lines only (samples x m)."""
    x = rng.standard_normal((N, m)) * np.asarray(scale)[:m]
    return apply_gains(x, np.ones(len(EDGES) - 1), mode="band", band_index=_bands())


GAINS = np.array([0.97, 0.9 * np.exp(0.1j), 0.73 * np.exp(-0.05j), 0.77, 0.85 * np.exp(0.2j)])


def _answer(target, gains=GAINS):
    """y0 / level of a rig that is wrong by exactly one complex gain per band: r / alpha_b."""
    return apply_gains(target, 1.0 / gains, mode="band", band_index=_bands())


def test_a_rig_wrong_by_a_gain_per_band_has_no_shape_error():
    r = _in_band(np.random.default_rng(0))
    e = _shape(r, LEVEL * _answer(r))
    assert e.shape == (int(np.flatnonzero(_bands() >= 0)[-1]) + 1, 3)
    assert np.max(np.abs(e)) < 1e-9 * np.max(np.abs(np.fft.rfft(r, axis=0)))


def test_the_shape_error_is_what_no_band_gain_explains():
    rng = np.random.default_rng(1)
    r = _in_band(rng)
    delta = 0.2 * _in_band(rng)                           # the model's error line by line, noise-free
    e = _shape(r, LEVEL * (_answer(r) + delta))
    want = -np.fft.rfft(delta, axis=0)[:e.shape[0]]
    np.testing.assert_allclose(e, want, atol=1e-6 * np.max(np.abs(want)))


def test_noise_is_not_corrected():
    """y0 with transducer noise (white, in and above the band) at 30 % of the target at 10 %: the
    shape error is that noise x 10 (3 x the target), and the weights take out nearly all of it."""
    rng = np.random.default_rng(2)
    r = _in_band(rng)
    y0 = LEVEL * _answer(r)
    noise = 0.3 * np.std(y0, axis=0) * rng.standard_normal((N, 3))
    e = _shape(r, y0 + noise)
    inband_noise = np.fft.rfft(noise / LEVEL, axis=0)[:e.shape[0]] * (_bands()[:e.shape[0], None] >= 0)
    assert np.linalg.norm(e) < 0.2 * np.linalg.norm(inband_noise)
    # the floor by Parseval is the mean power of the lines above the band
    y = np.fft.rfft(y0 + noise, axis=0)
    lines = e.shape[0]
    floor = noise_power_per_line(np.sum(np.abs(y[:lines]) ** 2, axis=0), line_power(y0 + noise), N, lines)
    np.testing.assert_allclose(floor, np.mean(np.abs(y[lines:]) ** 2, axis=0), rtol=1e-9)
    # without lines above the band no floor can be read: nothing is corrected
    to_nyquist = band_lines(N, FS, [0.0, 1.0, 3.0, 8.0, 16.0, FS / 2])
    assert noise_power_per_line(np.zeros(3), np.ones(3), N, N // 2 + 1) is None
    assert np.all(_shape(r, y0 + noise, bands=to_nyquist) == 0)


def test_a_signal_well_above_the_noise_floor_is_kept():
    rng = np.random.default_rng(3)
    r = _in_band(rng)
    delta = 0.2 * _in_band(rng)
    y0 = LEVEL * (_answer(r) + delta)
    noise = 1e-3 * np.std(y0, axis=0) * rng.standard_normal((N, 3))
    e = _shape(r, y0 + noise)
    want = -np.fft.rfft(delta, axis=0)[:e.shape[0]]
    assert np.linalg.norm(e - want) < 0.02 * np.linalg.norm(want)


def test_the_shape_error_is_at_most_the_target_rms():
    rng = np.random.default_rng(4)
    r = _in_band(rng)
    wild = 30.0 * _in_band(rng)                          # a 10 % answer nothing like the full-level one
    e = _shape(r, LEVEL * wild)
    np.testing.assert_allclose(np.sum(np.abs(e) ** 2, axis=0), line_power(r), rtol=1e-9)   # at the bound
    # a band with no descent (alpha_b = 0) has no shape correction
    dead = GAINS.copy()
    dead[2] = 0.0
    e = _shape(r, LEVEL * _answer(r), gains=dead)
    assert np.all(e[_bands()[:e.shape[0]] == 2] == 0)


def test_the_nonlinearity_index_takes_the_shape_correction_as_a_second_regressor():
    """A linear rig's first step with a shape correction answers c Y0 + c' E_s per band: the
    index with E_s is zero, without it the shape part reads as nonlinear."""
    rng = np.random.default_rng(5)
    bands = _bands()
    lines = int(np.flatnonzero(bands >= 0)[-1]) + 1
    y0 = np.fft.rfft(_in_band(rng, m=1), axis=0)[:lines]
    es = np.fft.rfft(_in_band(rng, m=1), axis=0)[:lines]
    y1 = y0 * 8.0 * np.exp(0.2j) + 0.4 * es
    assert nonlinearity_index(y0, y1, bands, es)[0] < 1e-9
    assert nonlinearity_index(y0, y1, bands)[0] > 0.02


def test_the_option_is_checked():
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(CampaignError, match="initial_shape"):
            replace(QNILC_PRESETS[DEFAULT_PRESET], initial_shape=bad)
    assert QNILC_PRESETS[DEFAULT_PRESET].initial_shape == 0.4
    assert all(p.initial_shape == 0.0 for k, p in QNILC_PRESETS.items() if k != DEFAULT_PRESET)


def _first_to_tolerance(name, configs, seed=0):
    from ilc_drivefile.core.targets import default_target_for
    from rig_sim.core.zoo import make_zoo_rig, zoo_target
    target = zoo_target(name, default_target_for(make_zoo_rig(name).response_channels).data)
    est = identify(make_zoo_rig(name, seed=seed), configs[0])
    out = []
    for cfg in configs:
        res = run_campaign(make_zoo_rig(name, seed=seed + 1), target, cfg, estimate=est)
        out.append(next((r.playouts_total for r in res.iterations if r.max_rms_error_pct < 1.0), None))
    return out


def test_on_the_full_vehicle_the_default_beats_the_best_classical_gain():
    """The zoo's 12-channel vehicle: classical 0.875, the best fixed gain, needs 6 playouts, as
    the default did without the shape correction; with it 5."""
    base = CampaignConfig(max_iterations=6, seed=0)
    without = replace(base, qnilc=replace(QNILC_PRESETS[DEFAULT_PRESET], initial_shape=0.0))
    mine, other, classical = _first_to_tolerance(
        "full-vehicle", [base, without, replace(base, method="classical", gain=0.875)])
    assert classical == 6 and other == 6, (other, classical)
    assert mine is not None and mine < classical, (mine, classical)


def test_on_a_noisy_linear_rig_the_first_step_is_not_worse():
    """A linear rig with 5x the transducer noise: y0 / 0.1 carries ten times the noise, which the
    weights keep out of the first step (k = 1: 0.84 %, without the shape correction 0.90 %,
    with it but without the weights 1.53 %)."""
    from rig_sim.core.published import benign_linear_rig
    from ilc_drivefile.core.targets import default_target_for
    target = default_target_for(benign_linear_rig(seed=0).response_channels).data
    base = CampaignConfig(max_iterations=1, seed=0)
    without = replace(base, qnilc=replace(QNILC_PRESETS[DEFAULT_PRESET], initial_shape=0.0))
    est = identify(benign_linear_rig(noise_pct=0.1, seed=0), base)
    errs = [run_campaign(benign_linear_rig(noise_pct=0.1, seed=1), target, cfg, estimate=est)
            .iterations[1].max_rms_error_pct for cfg in (base, without)]
    assert errs[0] <= 1.05 * errs[1], errs
