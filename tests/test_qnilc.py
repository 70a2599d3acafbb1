"""QNILC core (paper section IV): Broyden secant condition, optimal gain, monotonic error."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import road_like_target
from dataclasses import replace

from ilc_drivefile.core.campaign import QNILC_PRESETS, CampaignConfig, run_campaign
from ilc_drivefile.core.ilc import broyden_update, exact_line_search_gain, optimal_gain, search_direction
from ilc_drivefile.core.spectra import line_power
from ilc_drivefile.core.stepgains import apply_gains, band_gains, band_lines
from rig_sim.core.published import benign_linear_rig

FS = 256.0


def _random_lines(rng, L, n, m):
    return rng.standard_normal((L, n, m)) + 1j * rng.standard_normal((L, n, m))


def test_broyden_update_satisfies_the_secant_condition_on_every_updated_line():
    rng = np.random.default_rng(1)
    n = 512
    L = n // 2 + 1
    z = _random_lines(rng, L, 3, 3)
    s = rng.standard_normal((n, 3))
    dy = rng.standard_normal((n, 3))
    z_new, mask = broyden_update(z, s, dy)
    assert mask.sum() > 0.9 * L
    S, DY = np.fft.rfft(s, axis=0), np.fft.rfft(dy, axis=0)
    lhs = np.einsum("lnm,lm->ln", z_new[mask], DY[mask])
    np.testing.assert_allclose(lhs, S[mask], rtol=1e-9, atol=1e-9 * np.abs(S).max())
    np.testing.assert_array_equal(z_new[~mask], z[~mask])   # skipped lines are untouched


def test_broyden_skips_lines_without_energy_and_outside_the_band():
    rng = np.random.default_rng(2)
    n = 256
    z = _random_lines(rng, n // 2 + 1, 2, 2)
    z[100:] = 0.0                                  # outside the control band
    t = np.arange(n) / FS
    s = np.stack([np.sin(2 * np.pi * 10 * t), np.cos(2 * np.pi * 10 * t)], axis=1)  # one line only
    dy = s @ np.array([[1.0, 0.2], [0.1, 0.9]])
    _, mask = broyden_update(z, s, dy)
    assert mask.sum() == 1 and mask[10]


def test_optimal_gain_equals_exact_line_search_gain_on_a_linear_plant():
    rig = benign_linear_rig(noise_pct=0.0)
    rng = np.random.default_rng(3)
    target = road_like_target(seconds=8.0)
    u = 0.3 * rng.standard_normal(target.shape) * np.array([100.0, 100.0, 1.0])
    y = rig.play(u)
    e = target - y
    # a deliberately wrong impedance: the gain must still be the exact one along d
    g = rig.frequency_response(np.fft.rfftfreq(target.shape[0], 1 / FS))
    f = np.fft.rfftfreq(target.shape[0], 1 / FS)
    z = np.linalg.pinv(g) * 0.6 * (f < 50)[:, None, None]
    d = search_direction(z, e)
    lam = 0.1
    y_hat = rig.play(u + lam * d)
    w = 1.0 / np.sqrt(np.mean(target ** 2, axis=0))
    alpha = optimal_gain(e, y_hat - y, lam, w)                  # eq 26
    g_d = rig.play(d)                                           # G d of a linear plant (zero state)
    exact = exact_line_search_gain(e, g_d, w)                   # eq 21
    assert alpha == pytest.approx(exact, rel=1e-9)
    assert 1.4 < alpha < 1.9                                    # ~1/0.6, not a trivial 1


def test_complex_band_gains_are_exact_for_a_gain_and_phase_error_per_band_on_a_linear_plant():
    """Eq 20 takes alpha in C: per band, a complex gain undoes a model wrong by a gain and a phase."""
    rig = benign_linear_rig(noise_pct=0.0)
    target = road_like_target(seconds=8.0)
    n = target.shape[0]
    f = np.fft.rfftfreq(n, 1 / FS)
    factor = np.where(f < 5, 0.5 * np.exp(0.6j), 0.8 * np.exp(-0.4j))
    z = np.linalg.pinv(rig.frequency_response(f)) * (factor * (f < 50))[:, None, None]
    d = search_direction(z, target)
    dy = rig.play(0.1 * d)
    bands = band_lines(n, FS, [0.0, 5.0, 50.0])
    gains = band_gains(np.fft.rfft(target, axis=0), np.fft.rfft(dy, axis=0), float(line_power(dy).sum()),
                       np.ones(3), bands, np.array([0.1])).gains
    np.testing.assert_allclose(gains, 1.0 / factor[[0, -1]] * np.array([1.0, 1.0]), rtol=5e-3)
    real = np.abs(gains) * np.cos(np.angle(gains))                  # the best real gains per band
    from ilc_drivefile.core.signals import relative_rms_error_pct
    e_complex = relative_rms_error_pct(target, rig.play(apply_gains(d, gains, bands))).max()
    e_real = relative_rms_error_pct(target, rig.play(apply_gains(d, real.astype(complex), bands))).max()
    assert e_complex < 2.0 < 0.5 * e_real          # real gains cannot undo the phase error


@pytest.mark.parametrize("variant", ["paper", "adaptive", "fast", "complex-band"])
def test_error_never_increases_between_accepted_iterations_on_a_linear_plant(variant):
    """The theorem of section IV-C: ||e_{k+1}|| <= ||e_k|| with the optimal gain."""
    rig = benign_linear_rig(noise_pct=0.01, seed=4)
    target = road_like_target(seconds=8.0)
    cfg = CampaignConfig(method="qnilc", identification_s=16.0, nfft=256, tolerance_pct=1e-3,
                         max_iterations=4, qnilc=QNILC_PRESETS[variant])
    from ilc_drivefile.core.campaign.context import make_context
    ctx = make_context(target, cfg, rig.sample_rate)

    class Accepted:                       # the error over the played record, as the safeguard compares it
        total: list = []

        def playout_done(self, playout):
            if playout.purpose in ("initial", "iteration"):
                self.total.append(ctx.total_error(playout.response))
    seen = Accepted()
    res = run_campaign(rig, target, cfg, seen)
    assert not res.failed, res.stop_reason
    total = seen.total
    assert len(total) >= 3
    assert np.all(np.diff(total) <= 1e-12 * total[0]), total
