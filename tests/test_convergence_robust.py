"""The default method's fallbacks: after a rejected step it still descends; backtracking halves
the step and stops only when no descent exists; the first step's trust in the initial playout;
the next gains move towards the classical gain where a band's pair explains little; the paper's
preset as printed on a linear rig; the rig zoo builds."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import road_like_target
from ilc_drivefile.core.campaign import (DEFAULT_PRESET, QNILC_PRESETS, BandGainOptions, CampaignConfig,
                                         GlobalGainOptions, Observer, run_campaign)
from ilc_drivefile.core.campaign.context import make_context
from rig_sim.core.published import benign_linear_rig
from rig_sim.core.zoo import ZOO, ZOO_DOC, ZOO_NAMES, make_zoo_rig, zoo_target


def _small(**kw) -> CampaignConfig:
    return CampaignConfig(**{"identification_s": 16.0, "nfft": 256, **kw})


def _totals(target, res):
    w = 1.0 / np.sqrt(np.mean(target ** 2, axis=0))
    return [float(np.sum(((target - r.response) * w) ** 2)) for r in res.iterations]


class MisleadingInitial:
    """A noise-free linear rig whose transducers read 20 % of the truth during the initial
    playout only: the gain it measures is 5 times too high, the default's first step (the
    geometric mean with the model's 1, about 2.2, clipped to 2) overshoots (misleading
    estimates, as a drifting calibration gives)."""

    def __init__(self) -> None:
        self.inner = benign_linear_rig(noise_pct=0.0)
        self.sample_rate = self.inner.sample_rate
        self.drive_limits = self.inner.drive_limits

    def play(self, drive, purpose="", iteration=-1):
        y = self.inner.play(drive)
        return 0.2 * y if purpose == "initial" else y


def test_the_default_descends_after_a_rejected_step_on_a_plant_where_a_full_step_overshoots():
    target = road_like_target(seconds=8.0)
    rig = MisleadingInitial()
    res = run_campaign(rig, target, _small(max_iterations=6), keep_histories=True)
    assert res.playouts["rejected"] >= 1                       # the full step did overshoot
    assert res.iterations[1].playouts["rejected"] >= 1         # ... the first one, and was replayed
    w = 1.0 / np.sqrt(np.mean(target ** 2, axis=0))
    true0 = float(np.sum(((target - rig.inner.play(res.iterations[0].drive)[rig_section(res)]) * w) ** 2))
    totals = [true0] + _totals(target, res)[1:]
    assert all(b < a for a, b in zip(totals, totals[1:])), totals
    assert res.converged, res.stop_reason


def rig_section(res) -> slice:
    lead = int(round(res.config.scales(res.sample_rate).lead_s * res.sample_rate))
    return slice(lead, res.iterations[0].drive.shape[0] - lead)


class Reversing:
    """A rig that answers the initial playout truly and every later drive change the wrong way:
    y = y0 - 2 (G u - G u0). No step along Z e can descend."""

    def __init__(self) -> None:
        self.inner = benign_linear_rig(noise_pct=0.0)
        self.sample_rate = self.inner.sample_rate
        self.drive_limits = self.inner.drive_limits
        self.u0 = self.y0 = None

    def play(self, drive, purpose="", iteration=-1):
        y = self.inner.play(drive)
        if purpose == "initial":
            self.u0, self.y0 = drive, y
        if purpose in ("iteration", "estimating"):
            return self.y0 - 2.0 * (y - self.y0)
        return y


class Steps(Observer):
    def __init__(self) -> None:
        self.drives = []

    def playout_started(self, purpose, iteration, drive):
        if purpose == "iteration":
            self.drives.append(drive)


def test_backtracking_halves_the_step_and_stops_only_when_no_descent_exists():
    rig, steps = Reversing(), Steps()
    opt = QNILC_PRESETS[DEFAULT_PRESET]
    res = run_campaign(rig, road_like_target(seconds=6.0), _small(max_iterations=10), steps)
    assert res.stop_reason.startswith("no descent"), res.stop_reason
    assert res.playouts["rejected"] == 1 + opt.safeguard.max_halvings    # the first play, then every halving
    assert [r.iteration for r in res.iterations] == [0]
    size = [float(np.linalg.norm(d - rig.u0)) for d in steps.drives]
    # the first halving is the classical step 0.5 Z e (the default's fallback), then its halves
    np.testing.assert_allclose(np.array(size[2:]) / np.array(size[1:-1]), 0.5, rtol=1e-9)
    assert "classical step 0.5 Z e, halved 3 times" in res.stop_reason


def test_the_complex_halving_halves_the_step_itself_without_a_fallback_gain():
    rig, steps = Reversing(), Steps()
    default = QNILC_PRESETS[DEFAULT_PRESET]
    opt = replace(default, gains=replace(default.gains, fallback_gain=0.0, coherence_shrink=False))
    res = run_campaign(rig, road_like_target(seconds=6.0), _small(max_iterations=10, qnilc=opt), steps)
    assert res.stop_reason.startswith("no descent: the step along Z e, halved 4 times"), res.stop_reason
    size = [float(np.linalg.norm(d - rig.u0)) for d in steps.drives]
    np.testing.assert_allclose(np.array(size[1:]) / np.array(size[:-1]), 0.5, rtol=1e-9)


def _rejected_twice(opt, gains):
    """A strategy whose step (``gains``) was rejected and replayed once: (strategy, state, step memory)."""
    from ilc_drivefile.core.campaign.qnilc import QnilcStrategy
    from ilc_drivefile.core.campaign.state import CampaignState
    ctx = make_context(road_like_target(seconds=4.0), CampaignConfig(), 256.0)
    strategy, state = QnilcStrategy(opt, ctx), CampaignState()
    step = strategy.step_memory(state)
    step.gains, step.equiv, step.attempts = gains.copy(), gains.copy(), 2
    return strategy, state, step


def test_the_fallback_drops_the_learned_phases_and_later_halvings_halve_it():
    opt = QNILC_PRESETS[DEFAULT_PRESET]
    rotated = 0.9 * np.exp(1j * np.radians([0.0, 40.0, -60.0, 80.0, 10.0]))   # a wrong phase per band
    strategy, state, mem = _rejected_twice(opt, rotated)
    strategy.safeguard.after_rejection(state, mem, rotated)
    np.testing.assert_array_equal(mem.gains, np.full(5, 0.5 + 0j))          # real: the model's own direction
    np.testing.assert_array_equal(mem.equiv, mem.gains)
    assert mem.halvings == 1 and not state.stop_reason
    strategy.safeguard.after_rejection(state, mem, rotated)
    np.testing.assert_array_equal(mem.gains, np.full(5, 0.25 + 0j))
    for _ in range(opt.safeguard.max_halvings):
        strategy.safeguard.after_rejection(state, mem, rotated)
    assert state.stop_reason.startswith("no descent: the classical step 0.5 Z e, halved 3 times"), state.stop_reason


def test_a_real_gain_is_halved_without_a_fallback():
    fast = QNILC_PRESETS["fast"]
    opt = replace(fast, safeguard=replace(fast.safeguard, backtrack=True))
    real = np.array([0.9])
    strategy, state, mem = _rejected_twice(opt, real)
    strategy.safeguard.after_rejection(state, mem, real)
    np.testing.assert_allclose(mem.gains, 0.5 * real)


def test_without_backtracking_the_safeguard_stops_after_three_plays():
    res = run_campaign(Reversing(), road_like_target(seconds=6.0),
                       _small(max_iterations=10, qnilc=replace(QNILC_PRESETS[DEFAULT_PRESET],
                                                               safeguard=replace(QNILC_PRESETS[DEFAULT_PRESET].safeguard,
                                                                                 backtrack=False))))
    assert res.stop_reason.startswith("safeguard")
    assert res.playouts["rejected"] == 1                      # no usable hindsight gain: it stops at once


def test_the_paper_preset_reaches_one_percent_within_five_iterations_on_a_noise_free_linear_rig():
    target = road_like_target(seconds=8.0)
    res = run_campaign(benign_linear_rig(noise_pct=0.0), target,
                       _small(qnilc=QNILC_PRESETS["paper"], max_iterations=5))
    assert QNILC_PRESETS["paper"].step == 0.1 and isinstance(QNILC_PRESETS["paper"].gains, GlobalGainOptions)
    assert res.converged and res.converged_at <= 5, [r.max_rms_error_pct for r in res.iterations]
    assert res.playouts["estimating"] == res.converged_at     # an estimating playout before every step


@pytest.mark.parametrize("name", ZOO_NAMES)
def test_every_zoo_rig_builds_with_its_target(name):
    rig = make_zoo_rig(name, seed=1, noise_pct=0.0)
    from ilc_drivefile.core.targets import default_target_for
    target = zoo_target(name, default_target_for(rig.response_channels).data)
    n = len(rig.drive_channels)
    assert rig.sample_rate == 256.0 and n == (12 if name == "full-vehicle" else 3) and target.shape[1] == n
    assert name in ZOO_DOC
    y = rig.play(np.zeros((512, n)))
    assert y.shape == (512, n) and np.allclose(y, 0.0, atol=1e-6)   # noise off: at rest, no response


def test_unknown_zoo_names_are_refused_in_one_line():
    assert ZOO["full-vehicle"] is not None
    with pytest.raises(ValueError, match="nope"):
        make_zoo_rig("nope")


def test_trusted_gains_are_the_geometric_mean_with_the_model_and_keep_no_descent():
    from ilc_drivefile.core.stepgains import trusted_gains
    np.testing.assert_allclose(trusted_gains(np.array([4.0, 0.25]), 0.5), [2.0, 0.5])
    np.testing.assert_allclose(trusted_gains(np.array([4.0, 0.25]), 0.0), [1.0, 1.0])
    g = np.array([4.0 * np.exp(0.4j), 0.0, -0.5 + 0.1j])
    t = trusted_gains(g, 0.5)
    np.testing.assert_allclose(t[0], 2.0 * np.exp(0.2j))
    assert t[1] == 0.0 and t[2] == g[2]                       # "no descent" is never made a step
    np.testing.assert_allclose(trusted_gains(np.array([-0.3, 1.7]), 0.5), [-0.3, np.sqrt(1.7)])
    # at most max_ratio times the measured gain: 0.25 -> 0.5 would be twice the pair's prediction
    np.testing.assert_allclose(trusted_gains(np.array([0.25, 0.81]), 0.5, max_ratio=1.25), [0.3125, 0.9])
    c = trusted_gains(np.array([0.25 * np.exp(0.2j)]), 0.5, max_ratio=1.25)
    np.testing.assert_allclose(c, [0.3125 * np.exp(0.1j)])
    assert trusted_gains(g, 1.0) is not None and np.array_equal(trusted_gains(g, 1.0), g)


class ScaledInitial(MisleadingInitial):
    """The misleading rig with the initial playout read at ``factor`` of the truth."""

    def __init__(self, factor: float) -> None:
        super().__init__()
        self.factor = factor

    def play(self, drive, purpose="", iteration=-1):
        y = self.inner.play(drive)
        return self.factor * y if purpose == "initial" else y


def test_the_first_step_plays_the_initial_gains_to_the_power_of_the_trust(monkeypatch):
    """Per band, the first step's drive is alpha_b^t Z r: the gains the initial pair measured
    (about 1.6: the initial playout reads 62.5 %) shrunk in log space by ``initial_trust``.

    The strategy's step as proposed, line by line: the runner's boundary that fades the drive's
    ends to zero (core/campaign/driveends.py, tested in test_drive_ends.py) is taken out here."""
    import ilc_drivefile.core.campaign.runner as runner
    from ilc_drivefile.core.stepgains import band_lines
    monkeypatch.setattr(runner, "zero_ends", lambda drive, taper: drive)
    target = road_like_target(seconds=8.0)
    first, u0 = {}, None
    for trust in (1.0, 0.5, 0.0):
        default = QNILC_PRESETS[DEFAULT_PRESET].without("initial-shape")                      # Z r alone
        opt = replace(default, gains=replace(default.gains, initial_trust=trust))
        res = run_campaign(ScaledInitial(0.625), target, _small(max_iterations=1, qnilc=opt), keep_histories=True)
        first[trust], u0 = res.iterations[1].drive, res.iterations[0].drive
    n = u0.shape[0]
    from ilc_drivefile.core.stepgains import log_band_edges
    bands = band_lines(n, res.sample_rate, log_band_edges(res.config.band, opt.gains.bands_per_decade))
    d0 = np.fft.rfft(u0, axis=0) / res.config.initial_level          # Z r (tapered): u0 = level Z r
    spec = {t: np.fft.rfft(d, axis=0) for t, d in first.items()}
    strong = np.abs(d0).sum(axis=1) > 1e-3 * np.abs(d0).sum(axis=1).max()
    strong[0] = False                                                  # the mean: a real line
    for b in range(int(bands.max()) + 1):
        lines = (bands == b) & strong
        if not lines.any():
            continue
        ratio = {t: spec[t][lines] / d0[lines] for t in spec}
        alpha = np.median(ratio[1.0].real) + 1j * np.median(ratio[1.0].imag)
        assert 1.4 < abs(alpha) < 1.8                                  # the misleading 1/0.625
        np.testing.assert_allclose(ratio[1.0], alpha, rtol=1e-6)       # one complex gain per band
        np.testing.assert_allclose(ratio[0.5], np.sqrt(abs(alpha)) * np.exp(0.5j * np.angle(alpha)), rtol=1e-6)
        np.testing.assert_allclose(ratio[0.0], 1.0, rtol=1e-6)


def test_a_rig_far_more_responsive_than_its_model_is_not_driven_above_1_25_times_the_target():
    """The model (an FRF a quarter of the truth, as an old FRF of a stiffer specimen would be)
    says the rig answers 4 x less than it does: the initial pair measures 0.25, shrunk halfway
    that would be 0.5 and twice the target; the first step plays 1.25 x 0.25 instead."""
    from ilc_drivefile.core.campaign import identify
    target = road_like_target(seconds=8.0)
    cfg = _small(max_iterations=1)
    est = identify(benign_linear_rig(noise_pct=0.0), cfg)
    wrong = replace(est, frf=0.25 * est.frf)
    res = run_campaign(benign_linear_rig(noise_pct=0.0), target, cfg, estimate=wrong, keep_histories=True)
    assert res.playouts["rejected"] == 0
    sec = rig_section(res)
    u0, u1 = res.iterations[0].drive[sec], res.iterations[1].drive[sec]
    ratio = float(np.sum(u1 * u0) / np.sum(u0 * u0)) * res.config.initial_level
    assert ratio == pytest.approx(1.25 * 0.25, rel=0.03)
    peak = np.max(np.abs(res.iterations[1].response[sec]) / np.max(np.abs(target), axis=0))
    assert peak < 1.4                                           # about 1.25 x the target, not 2 x


def test_the_default_preset_trusts_the_initial_playout_halfway():
    assert QNILC_PRESETS[DEFAULT_PRESET].gains.initial_trust == 0.5
    assert QNILC_PRESETS["fast"].gains.initial_trust == 1.0 and QNILC_PRESETS["paper"].gains.initial_trust == 1.0


@pytest.mark.parametrize("bad", [(0.6, 0.3), (0.2, 1.5), (0.5,), (float("nan"), 0.6), "0.3"])
def test_a_coherence_trust_that_is_not_lo_below_hi_in_zero_to_one_is_refused(bad):
    with pytest.raises(ValueError, match="coherence_trust"):
        BandGainOptions(fallback_gain=0.5, coherence_trust=bad)


def test_a_band_whose_hindsight_gain_collapsed_to_zero_is_retried_at_the_fallback_gain():
    opt = QNILC_PRESETS[DEFAULT_PRESET]
    prior = np.array([0.0, 0.0, 0.7 * np.exp(0.3j), 0.9, -0.2 + 0.1j])       # two dropped, one backwards
    strategy = _rejected_twice(opt, prior)[0]
    ones = np.ones(5)                                                            # every band well explained
    retried = strategy.gains.next_gains(prior, ones)
    np.testing.assert_array_equal(retried, [0.5, 0.5, prior[2], prior[3], 0.5])
    assert retried.dtype == prior.dtype
    off = _rejected_twice(replace(opt, gains=replace(opt.gains, fallback_gain=0.0, coherence_shrink=False)), prior)[0]
    np.testing.assert_array_equal(off.gains.next_gains(prior, ones), [0, 0, prior[2], prior[3], 0])   # dropped for good


def test_band_coherence_is_one_where_the_step_explains_the_error_and_small_where_it_does_not():
    from ilc_drivefile.core.spectra import filter_by_lines, line_power
    from ilc_drivefile.core.stepgains import band_gains, band_lines
    n, fs = 4096, 256.0
    rng = np.random.default_rng(11)
    bands = band_lines(n, fs, [0.0, 1.0, 3.0, 8.0, 16.0, 50.0])
    e = rng.standard_normal((n, 3))
    lines = np.where(bands == 2, 1.0, 0.0)                           # 3-8 Hz: the error itself, rotated 30 deg
    explained = filter_by_lines(e, lines * 0.8 * np.exp(0.5j))
    unrelated = filter_by_lines(rng.standard_normal((n, 3)), np.where(bands >= 0, 1.0, 0.0) * (bands != 2))
    w = np.array([1.0, 0.5, 2.0])
    dy = explained + unrelated
    m = band_gains(np.fft.rfft(e, axis=0), np.fft.rfft(dy, axis=0), float(line_power(dy) @ w ** 2), w, bands,
                   np.array([0.6]))
    g, rho = m.gains, m.coherence
    assert rho[2] == pytest.approx(1.0, abs=1e-9)
    assert g[2] == pytest.approx(0.6 / (0.8 * np.exp(0.5j)), rel=1e-9)    # eq 20: scale and phase undone
    assert np.all(rho[[0, 1, 3, 4]] < 0.2), rho                        # independent noise explains little
    assert np.all((rho >= 0) & (rho <= 1))


def test_the_next_gain_moves_towards_the_fallback_gain_as_the_coherence_falls():
    opt = QNILC_PRESETS[DEFAULT_PRESET]
    assert opt.gains.coherence_shrink and opt.gains.fallback_gain == 0.5
    prior = np.array([1.2, 0.9 * np.exp(0.4j), 0.3, 0.8, 1.0 + 0j])
    strategy = _rejected_twice(opt, prior)[0]
    assert opt.gains.coherence_trust == (0.3, 0.6)
    rho = np.array([1.0, 0.0, 0.45, 0.3, 0.6])      # trusted, classical, halfway, classical, trusted
    np.testing.assert_allclose(strategy.gains.next_gains(prior, rho), [1.2, 0.5, 0.4, 0.5, 1.0])
    off = _rejected_twice(replace(opt, gains=replace(opt.gains, coherence_shrink=False)), prior)[0]
    np.testing.assert_array_equal(off.gains.next_gains(prior, rho), prior)
    np.testing.assert_array_equal(strategy.gains.next_gains(prior, None), prior)   # no coherence measured
