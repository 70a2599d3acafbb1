"""The default wherever a lab runs it (core/campaign/scales.py, limits.py, shapers/drift.py; rig_sim.core.envelope):
every line Z acts on has a gain band at any rate, band and length; a linear rig converges in two
playouts at 512 and 1024 Hz with bands to 120 and 200 Hz; units do not change a count; drive
limits that bind on a few samples are never crossed and leave no more error than the converged
drive clipped by hand; a drifting rig is tracked as well as by the best fixed gain."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import playouts_to_tolerance
from ilc_drivefile.core.campaign import CampaignConfig, identify, run_campaign
from ilc_drivefile.core.campaign.context import make_context
from ilc_drivefile.core.campaign.gainrules import BandGains
from ilc_drivefile.core.campaign.presets import COMPLEX_BAND
from ilc_drivefile.core.campaign.scales import auto_nfft
from ilc_drivefile.core.impedance import record_impedance
from ilc_drivefile.core.frf import FrfEstimate
from rig_sim.core.envelope import EnvelopeCase, draw_cases


def _case(**kw) -> EnvelopeCase:
    base = dict(name="t", sample_rate=512.0, band=(0.25, 120.0), seconds=20.0, channels=3, response_unit=1000.0,
                drive_unit=1.0, loop_ratio=np.array([0.7, 0.9, 1.1]), loop_damping=np.array([0.5, 0.6, 0.45]),
                coupling=0.15, structure_seed=3, noise_pct=0.01)
    base.update(kw)
    return EnvelopeCase(**base)


def _playouts(case: EnvelopeCase, configs: list, iterations: int = 6) -> list:
    """Playouts to 1 % (None: not reached) of each config: one identification (the rig's playout 0)."""
    def make(seed: int):
        rig = case.make(seed)
        rig.playouts = seed              # the campaigns' rig has played the identification already
        return rig
    return playouts_to_tolerance(make, case.target(), [replace(c, band=case.band, max_iterations=iterations)
                                                       for c in configs])


def test_the_scales_at_the_default_band_and_rate_are_the_measured_ones():
    sc = CampaignConfig().scales(256.0)
    assert (sc.nfft, sc.identification_s, sc.f_corner, sc.lead_s) == (1024, 64.0, 5.0, 1.0)
    assert CampaignConfig(band=(0.25, 200.0)).scales(1024.0).nfft == 4096          # 0.25 Hz lines at 1024 Hz
    assert CampaignConfig(band=(0.0, 50.0)).scales(256.0).nfft == 1024            # f_hi / 200 when f_lo = 0
    assert CampaignConfig(nfft=256, identification_s=16.0, lead_s=0.5).scales(256.0).nfft == 256   # given: kept


@pytest.mark.parametrize("draw", range(40))
def test_every_line_z_acts_on_has_a_gain_band(draw):
    rng = np.random.default_rng(draw)
    fs = float(np.exp(rng.uniform(np.log(128.0), np.log(4096.0))))
    hi = rng.uniform(0.05, 0.45) * fs
    lo = rng.choice([0.0, float(np.exp(rng.uniform(np.log(0.05), np.log(hi / 5))))])
    cfg = CampaignConfig(band=(lo, hi))
    n = int(rng.integers(1000, 200000))
    ctx = make_context(np.ones((n, 2)) + np.arange(n)[:, None] * 1e-3, cfg, fs)
    nfft = auto_nfft(cfg.band, fs)
    freqs = np.fft.rfftfreq(nfft, 1 / fs)
    est = FrfEstimate(freqs=freqs, frf=np.ones((freqs.size, 2, 2), complex) * np.eye(2), coherence=np.ones((freqs.size, 2)),
                      drive_rms=np.ones(2), response_rms=np.ones(2), averages=16)
    z = record_impedance(est, band=cfg.band, sample_rate=fs, num_samples=ctx.num_samples)
    gains = BandGains(COMPLEX_BAND.gains, ctx)
    active = np.flatnonzero(np.any(z.lines != 0, axis=(1, 2)))
    assert active.size and np.all(gains.band_index[active] >= 0), (fs, lo, hi, n)
    assert gains.lines >= active[-1] + 1


@pytest.mark.parametrize("fs,band", [(512.0, (0.25, 120.0)), (1024.0, (0.25, 200.0)), (256.0, (0.25, 80.0))])
def test_a_linear_rig_converges_in_two_playouts_at_any_rate_and_band(fs, band):
    mine, classical = _playouts(_case(sample_rate=fs, band=band), [CampaignConfig(),
                                                                   CampaignConfig(method="classical", gain=1.0)])
    assert mine == 2 and classical == 2, (mine, classical)


def test_units_do_not_change_a_count():
    counts = [_playouts(_case(response_unit=u, drive_unit=v, nonlinear="hardening", nonlinear_strength=0.3),
                        [CampaignConfig()], iterations=8)[0] for u, v in ((1.0, 1.0), (1e-3, 1e3), (1e6, 1e-3))]
    assert counts[0] is not None and counts == [counts[0]] * 3, counts


def test_a_drifting_linear_rig_is_tracked_as_well_as_by_the_best_fixed_gain():
    """Every loop's gain +1.5 % per playout: the default reaches 1 % in as few playouts as the best
    of the fixed gains 0.5 .. 1.0 (without its drift shaper it needs one more)."""
    case = _case(drift=0.015, seconds=30.0)
    gains = (0.5, 0.625, 0.75, 0.875, 1.0)
    found = _playouts(case, [CampaignConfig(), CampaignConfig(qnilc=COMPLEX_BAND.without("drift"))]
                      + [CampaignConfig(method="classical", gain=g) for g in gains])
    mine, without, classical = found[0], found[1], [p for p in found[2:] if p is not None]
    assert mine is not None and classical and mine <= min(classical), (mine, classical)
    assert without is None or without > mine, (without, mine)


def _limited_and_by_hand(case: EnvelopeCase, iterations: int = 8):
    """The default's campaign on ``case`` with its limits, and the unconstrained converged drive
    (the default without the limits) clipped to them by hand and played: (result, context, by_hand %)."""
    target = case.target()
    cfg = CampaignConfig(band=case.band, max_iterations=iterations)
    est = identify(case.make(0), cfg)
    res = run_campaign(case.make(1), target, cfg, estimate=est)
    assert res.failure is None, res.failure          # the envelope rig raises on a crossing
    free = run_campaign(case.make(1, limits=False), target, cfg, estimate=est)
    rig = case.make(1)
    lim = rig.drive_limits * (1 - 1e-6)
    ctx = make_context(target, cfg, case.sample_rate)
    return res, ctx, ctx.rms_error_pct(rig.play(np.clip(free.final_drive, -lim, lim)))


def test_binding_drive_limits_on_a_linear_rig_leave_no_channel_worse_than_clipping_by_hand():
    """Limits that bind on 0.5 % of the converged drive's samples on two of three channels of a
    linear rig: every drive played is inside, and every channel's final error is below that of the
    unconstrained converged drive clipped to the limits by hand. The free channel, whose drive never
    reaches a limit, converges as if none bound (its drive does not take the limited responses'
    error, core/campaign/limitedchannels.py): measured 0.28 % against the clipped drive's 3.44 %
    (before, the projected campaign's fixed point Z e = 0 off the limits left it at 3.41 %)."""
    res, _, by_hand = _limited_and_by_hand(_case(limit_share=0.005, limited_channels=0.67))
    final = res.iterations[-1].rms_error_pct
    assert np.all(final <= by_hand), (final, by_hand)
    free = int(np.argmin(by_hand))
    assert final[free] < 0.25 * by_hand[free], (final, by_hand)
    assert res.limits is not None and res.limits["binding"]


def test_binding_drive_limits_on_a_hardening_rig_leave_no_more_total_error_than_clipping_by_hand():
    """The same limits on a hardening rig: every drive played is inside, and the final error, in
    eq 10's relative norm over the channels, is within 1 % of the clipped drive's (measured: every
    channel below it, 0.51 / 7.73 / 36.15 % against 4.12 / 8.03 / 36.50 %; with a level-dependent
    gain a limited channel's own fixed point can be a few per cent of itself above the clipped
    drive's, docs/method.md)."""
    res, ctx, by_hand = _limited_and_by_hand(_case(limit_share=0.005, limited_channels=0.67,
                                                   nonlinear="hardening", nonlinear_strength=0.2))
    final = res.iterations[-1].rms_error_pct
    assert float(np.sum(final ** 2)) <= 1.01 * float(np.sum(by_hand ** 2)), (final, by_hand)
    assert float(np.max(final)) <= 1.01 * float(np.max(by_hand)), (final, by_hand)
    assert res.limits is not None and res.limits["binding"]


def test_the_envelope_draws_stay_in_their_ranges_and_repeat():
    from rig_sim.core.envelope import MAX_SAMPLES_X_CHANNELS, RANGES
    a, b = draw_cases(30, 5), draw_cases(30, 5)
    assert [c.describe() for c in a] == [c.describe() for c in b]
    for c in a:
        assert RANGES["sample_rate"][0] <= c.sample_rate <= RANGES["sample_rate"][1]
        assert 0 < c.band[0] < c.band[1] <= 0.45 * c.sample_rate + 1e-6
        assert c.seconds * c.sample_rate * c.channels <= MAX_SAMPLES_X_CHANNELS * 1.01 or c.seconds <= 5.0
        assert 1 <= c.channels <= 24 and 0 <= c.limit_share <= 0.01 and 0 <= c.drift <= 0.03
