"""The error shapers' arithmetic (ilc_drivefile.core.campaign.shapers, core.windows, core.initialshape):
contact windows are found where a few windows answered far more than predicted and nowhere else;
window gains ask an overshooting window for less and a short one for more; channel gains give a
channel that wanted another step its own ratio where two pairs agree; the nonlinearity index
separates band-wise multiples from a hardening answer; the initial playout's shape error is what
no band gain explains, without its noise."""
from __future__ import annotations

import numpy as np
import pytest

from ilc_drivefile.core.campaign.shapers import ChannelGainOptions, WindowGainOptions
from ilc_drivefile.core.campaign.shapers.channelgains import channel_gains
from ilc_drivefile.core.campaign.shapers.contact import contact_scale
from ilc_drivefile.core.campaign.shapers.gate import chord_to_tangent, nonlinearity_index
from ilc_drivefile.core.campaign.shapers.windowgains import window_gains
from ilc_drivefile.core.ilc import apply_lines, scale_bands
from ilc_drivefile.core.initialshape import noise_power_per_line, shape_error_lines
from ilc_drivefile.core.spectra import line_power
from ilc_drivefile.core.stepgains import apply_gains, band_lines, band_sums
from ilc_drivefile.core.windows import scale_samples, window_length, window_sums

WINDOW = 32
GAIN_WINDOW = 128
FS, N, LEVEL = 256.0, 8192, 0.1
EDGES = [0.0, 1.0, 3.0, 8.0, 16.0, 50.0]
#: the default's contact rule
CONTACT = dict(threshold=1.5, max_share=0.1, min_excess=0.5, min_coherence=0.5, max_scale=8.0)
#: the default's window and channel gain ranges
RANGE = dict(zip(("lo", "hi"), WindowGainOptions().range))


def gain_sums(e, dy, window):
    """Per window: <e, dy>, <dy, dy>, <e, e> (the window gains' sums)."""
    cross, e_power, change = window_sums(dy, e, window)
    return cross, change, e_power


def ratios(*args, **kw):
    """channel_gains with the default's range and coherence unless given."""
    o = ChannelGainOptions()
    return channel_gains(*args, **{"lo": o.range[0], "hi": o.range[1], "min_coherence": o.coherence, **kw})


GAINS = np.array([0.97, 0.9 * np.exp(0.1j), 0.73 * np.exp(-0.05j), 0.77, 0.85 * np.exp(0.2j)])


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
    scale = contact_scale(*window_sums(dy, p, WINDOW), **CONTACT)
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
    scale = contact_scale(*window_sums(dy, p, WINDOW), **CONTACT)
    assert np.all(scale == 1.0), np.flatnonzero(scale != 1.0)


def test_the_scale_is_bounded_and_interpolated_between_window_centres():
    rng = np.random.default_rng(2)
    dy, p = _pair(rng, hot=(30,), hot_factor=100.0)
    scale = contact_scale(*window_sums(dy, p, WINDOW), **{**CONTACT, "max_scale": 8.0})
    assert scale[30, 0] == pytest.approx(1 / 8)
    per_sample = scale_samples(scale, dy.shape[0], WINDOW)
    assert per_sample.shape == dy.shape
    assert per_sample[30 * WINDOW + WINDOW // 2, 0] == pytest.approx(1 / 8)
    assert per_sample[29 * WINDOW + WINDOW // 2, 0] == 1.0 and per_sample[31 * WINDOW + WINDOW // 2, 0] == 1.0
    assert per_sample[30 * WINDOW, 0] == pytest.approx((1 + 1 / 8) / 2)      # halfway between two centres
    assert np.all(per_sample[:, 1] == 1.0)
    assert window_length(6.25, 50.0, 256.0) == 32 and window_length(0.001, 50.0, 256.0) == 4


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
    e = _road(n=40 * GAIN_WINDOW)
    dy = 0.8 * e.copy()                                         # the step removed 80 % everywhere ...
    dy[10 * GAIN_WINDOW:11 * GAIN_WINDOW, 0] *= 1.6                       # ... except: overshot in window 10
    dy[25 * GAIN_WINDOW:26 * GAIN_WINDOW, 0] *= 0.6                       # and fell short in window 25
    gains = window_gains(*gain_sums(e, dy, GAIN_WINDOW)[:2], lo=0.5, hi=2.0)
    assert gains.shape == (40, 2)
    np.testing.assert_allclose(gains[:, 1], 1.0, atol=1e-9)     # the other channel: as the channel's own gain
    # the short window answered less, so its ratio is trusted less (weight <dy,dy>_w / (<dy,dy>_w + mean))
    assert gains[10, 0] < 0.8 and gains[25, 0] > 1.1, (gains[10, 0], gains[25, 0])
    rest = np.delete(gains[:, 0], [10, 25])
    assert np.all(np.abs(rest - 1.0) < 0.05), rest
    assert np.all((gains >= 0.5) & (gains <= 2.0))


def test_quiet_windows_and_channels_that_did_not_descend_keep_their_error():
    e = _road(n=40 * GAIN_WINDOW)
    dy = 0.8 * e.copy()
    dy[5 * GAIN_WINDOW:6 * GAIN_WINDOW, 0] = 1e-6 * e[5 * GAIN_WINDOW:6 * GAIN_WINDOW, 0]   # almost no response change there
    dy[:, 1] = -dy[:, 1]                                                  # the step went the wrong way
    gains = window_gains(*gain_sums(e, dy, GAIN_WINDOW)[:2], **RANGE)
    assert gains[5, 0] == pytest.approx(1.0, abs=1e-6)
    assert np.all(gains[:, 1] == 1.0)
    assert window_gains(np.zeros((0, 2)), np.zeros((0, 2)), **RANGE).shape == (0, 2)


def test_window_sums_also_give_the_error_power():
    e, dy = _road(n=10 * GAIN_WINDOW), 0.5 * _road(n=10 * GAIN_WINDOW, seed=3)
    cross, change, power = gain_sums(e, dy, GAIN_WINDOW)
    np.testing.assert_allclose(cross.sum(axis=0), np.einsum("ij,ij->j", e, dy))
    np.testing.assert_allclose(change.sum(axis=0), np.einsum("ij,ij->j", dy, dy))
    np.testing.assert_allclose(power.sum(axis=0), np.einsum("ij,ij->j", e, e))


def _channel_sums(step):
    """<e, dy>, <dy, dy>, <e, e> of three channels whose response change is ``step[c]`` x e_c."""
    e = _road(n=20 * GAIN_WINDOW, channels=3, seed=5)
    dy = e * np.asarray(step)[None, :]
    return np.einsum("ij,ij->j", e, dy), np.einsum("ij,ij->j", dy, dy), np.einsum("ij,ij->j", e, e)


def test_a_channel_that_wanted_a_smaller_step_than_the_pooled_gain_gets_one():
    """Channel 2 answered 1.6x what the others did (a hardening vertical channel): it wanted a
    gain 1/1.6 of theirs; the pooled gain sits between, so its ratio is below 1 and theirs above."""
    w = np.ones(3)
    scale, ratio = ratios(*_channel_sums([1.0, 1.0, 1.6]), w, None)
    np.testing.assert_array_equal(scale, ratio)                    # the first pair's ratio is used as it is
    assert ratio[2] < 0.85 and np.all(ratio[:2] > 1.2), ratio
    beta = 1.0 / np.array([1.0, 1.0, 1.6])
    cross, change, _ = _channel_sums([1.0, 1.0, 1.6])
    np.testing.assert_allclose(ratio, beta / (cross.sum() / change.sum()))
    # equal answers: the channels wanted the pooled gain
    np.testing.assert_allclose(ratios(*_channel_sums([0.8, 0.8, 0.8]), w, None)[0], 1.0)
    # weights: with channel 2 weighted up the pooled gain moves towards its own
    assert ratios(*_channel_sums([1.0, 1.0, 1.6]), np.array([1.0, 1.0, 3.0]), None)[1][2] > ratio[2]


def test_a_ratio_is_used_only_where_the_last_two_pairs_agree_clipped_and_where_the_step_was_coherent():
    w = np.ones(3)
    sums = _channel_sums([1.0, 1.0, 1.6])
    _, first = ratios(*sums, w, None)
    scale, _ = ratios(*sums, w, first)                      # the same side of 1: used
    np.testing.assert_allclose(scale, first)
    flipped = np.array([0.9, 0.9, 1.3])                           # every channel on the other side last time
    np.testing.assert_array_equal(ratios(*sums, w, flipped)[0], 1.0)
    assert np.all(ratios(*sums, w, np.ones(2))[0] == 1.0)   # a previous ratio of another rig: none
    clipped = ratios(*_channel_sums([1.0, 1.0, 4.0]), w, None, lo=0.8, hi=1.25)[0]
    np.testing.assert_array_equal(clipped, [1.25, 1.25, 0.8])
    cross, change, power = sums
    noisy = power.copy()
    noisy[2] *= 4.0                                                 # coherence 0.25: its change is not along e
    np.testing.assert_allclose(ratios(cross, change, noisy, w, None, min_coherence=0.5)[0][2], 1.0)
    wrong_way = cross.copy()
    wrong_way[1] = -wrong_way[1]                                    # the step went the wrong way in channel 1
    assert ratios(wrong_way, change, power, w, None)[0][1] == 1.0
    assert np.all(ratios(-cross, change, power, w, None)[0] == 1.0)   # no descent pooled: none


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
    _, ratio = ratios(cross, change, power, np.ones(2), None)
    np.testing.assert_allclose(ratio[0], 1.0)
    np.testing.assert_allclose(ratio[1], [5 / 3, 5 / 6])      # gains 1 and 1/2 against the pooled 3/5
    # ones as the previous ratio: nothing is used on the first pair (the band channel gains' rule)
    assert np.all(ratios(cross, change, power, np.ones(2), np.ones((2, 2)))[0] == 1.0)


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
    return apply_gains(x, np.ones(len(EDGES) - 1), _bands())


def _answer(target, gains=GAINS):
    """y0 / level of a rig that is wrong by exactly one complex gain per band: r / alpha_b."""
    return apply_gains(target, 1.0 / gains, _bands())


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


def test_chord_to_tangent_is_one_on_a_linear_rig_and_the_quadratic_chords_secant_over_tangent():
    """Per band the chord c(x) = 1 + a (x^2 - x0^2) measured at x0 and X gives s / t, with
    s = (X c(X) - x0) / (X - x0) and t = c(X) + 2 a X^2; a linear rig (any complex multiple
    per band that is the level ratio) gives 1, and a step no larger than the initial one 1."""
    rng = np.random.default_rng(7)
    bands = _bands()
    lines = int(np.flatnonzero(bands >= 0)[-1]) + 1
    nb = int(bands.max()) + 1
    y0 = np.fft.rfft(_in_band(rng, m=2), axis=0)[:lines]
    x0, big = 0.1, np.linspace(0.8, 1.1, nb)
    weights = np.array([1.0, 2.0])
    per_line = big[bands[:lines]][:, None] / x0
    linear = chord_to_tangent(y0, y0 * per_line, bands, weights, big, x0, lo=0.5, hi=1.25)
    assert np.allclose(linear, 1.0)
    a = 0.3
    chord = 1.0 + a * (big ** 2 - x0 ** 2)
    stiff = y0 * per_line * chord[bands[:lines]][:, None]
    got = chord_to_tangent(y0, stiff, bands, weights, big, x0, lo=0.1, hi=10.0)
    secant = (big * chord - x0) / (big - x0)
    assert np.allclose(got, secant / (chord + 2.0 * a * big ** 2))
    assert np.all(got < 1.0)
    assert np.allclose(chord_to_tangent(y0, stiff, bands, weights, big, x0, lo=0.9, hi=1.0), np.maximum(got, 0.9))
    assert np.allclose(chord_to_tangent(y0, stiff, bands, weights, np.full(nb, x0), x0, lo=0.5, hi=1.25), 1.0)
