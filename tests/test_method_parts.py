"""Each part of the shipped default, switched off on the default itself: what it is there for, measured.

Each case is a rig where the part saves playouts (``QnilcOptions.without(part)`` needs more to
reach 1 % in every channel), found on the zoo and variant cases of
``scripts/benchmark_convergence`` (docs/method.md lists the figures); the gate keeps the parts
that need a nonlinear rig off a linear one; a campaign with every part in force resumes from
any checkpoint as the uninterrupted one.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import playouts_to_tolerance
from ilc_drivefile.core.campaign import (DEFAULT_PRESET, QNILC_PRESETS, CampaignConfig, identify, load_state,
                                         run_campaign)
from ilc_drivefile.core.targets import default_target_for

DEFAULT = QNILC_PRESETS[DEFAULT_PRESET]


def _zoo(name):
    from rig_sim.core.zoo import make_zoo_rig, zoo_target
    target = zoo_target(name, default_target_for(make_zoo_rig(name).response_channels).data)
    return (lambda seed, **kw: make_zoo_rig(name, seed=seed, **kw)), target


def _suspension(**params):
    from rig_sim.core.suspension import SuspensionRig
    make = (lambda seed, noise_pct=0.01: SuspensionRig(noise_pct=noise_pct, seed=seed, params=dict(params)))
    return make, default_target_for(make(0).response_channels).data


def _playouts(rig, seed: int, configs: list, iterations: int = 10) -> list:
    """Playouts to 1 % in every channel (None: not reached) of each config at ``seed``."""
    make, target = rig
    return playouts_to_tolerance(make, target, [replace(c, seed=seed, max_iterations=iterations) for c in configs],
                                 seed=seed)


def _without(part: str) -> CampaignConfig:
    return CampaignConfig(qnilc=DEFAULT.without(part))


@pytest.mark.parametrize("part,cases", [
    ("window-gains", [("reference", 3), ("reference", 4)]),      # the hardening bumper's late steps
    ("band-channel-gains", [("noisy", 2), ("full-vehicle", 1)]),  # ... per band
    ("initial-shape", [("resonance", 0), ("resonance", 1)]),      # the mode's shape at 10 %
])
@pytest.mark.slow
def test_a_part_of_the_default_saves_playouts_where_it_is_meant_to(part, cases):
    """Summed over two cases where the part matters: fewer playouts to 1 % with it than without it."""
    mine = without = 0
    for rig, seed in cases:
        a, b = _playouts(_zoo(rig), seed, [CampaignConfig(), _without(part)])
        assert a is not None, (part, rig, seed)
        mine, without = mine + a, without + (b if b is not None else 99)
    assert mine < without, (part, cases, mine, without)


@pytest.mark.slow
def test_the_channel_gains_cost_no_playout_where_they_saved_one_before_the_tangent_gains():
    """The channel gains saved a playout on bump-stop (seed 4) and the noisy rig (seed 4) before the
    second step's chord-to-tangent gains; with those in force the default takes as many without
    them (7 and 5), and never more with them (docs/method.md)."""
    for rig, seed in (("bump-stop", 4), ("noisy", 4), ("noisy", 2)):
        a, b = _playouts(_zoo(rig), seed, [CampaignConfig(), _without("channel-gains")])
        assert a is not None and (b is None or a <= b), (rig, seed, a, b)


def test_the_contact_windows_save_a_playout_on_a_stiff_rebound_stop():
    """The corner's rebound stop at 30 mm instead of 80 mm: a few impacts carry the vertical
    error after the first step; scaled down there, 1 % comes a playout sooner (7 against 8)."""
    mine, without, classical = _playouts(_suspension(rebound_gap=0.030), 0, [
        CampaignConfig(), _without("contact-windows"), CampaignConfig(method="classical", gain=0.75)], 12)
    assert mine is not None and without is not None and mine < without, (mine, without)
    assert classical is None or mine <= classical, (mine, classical)


@pytest.mark.slow
def test_the_first_step_shape_correction_beats_the_best_classical_gain_on_the_full_vehicle():
    """The 12-channel vehicle: what the band gains cannot learn there is how the rear forces answer
    the vertical drives; the 10 % playout shows it. Classical 0.875 is the best fixed gain."""
    mine, without, classical = _playouts(_zoo("full-vehicle"), 0, [
        CampaignConfig(), _without("initial-shape"), CampaignConfig(method="classical", gain=0.875)], 7)
    assert mine is not None and classical is not None and mine < classical, (mine, classical)
    assert without is None or mine < without, (mine, without)


def test_on_a_linear_rig_the_gate_keeps_the_nonlinear_parts_off():
    """The resonance rig (a zeta = 0.01 mode, whose ringing makes window ratios vary although
    nothing varies in time): the gate reads it linear, so without the window, channel and band
    channel gains the default plays the same drives."""
    make, target = _zoo("resonance")
    cfg = CampaignConfig(max_iterations=4, seed=0)
    est = identify(make(0), cfg)
    runs = [run_campaign(make(1), target, c, estimate=est, keep_histories=True)
            for c in (cfg, replace(cfg, qnilc=DEFAULT.without("window-gains").without("band-channel-gains")))]
    assert [r.iteration for r in runs[0].iterations] == [r.iteration for r in runs[1].iterations]
    for a, b in zip(runs[0].iterations, runs[1].iterations):
        np.testing.assert_array_equal(a.drive, b.drive)


def test_on_a_sharp_mode_the_default_keeps_the_identified_model():
    """A linear rig with a zeta = 0.005 mode at 11 Hz: the record's per-line secants at the mode are
    smeared by leakage, so Broyden's update (eq 19) would corrupt Z there. The default does not
    update Z, and needs fewer playouts than with the update and than the best fixed gain."""
    from rig_sim.core.zoo import resonance_rig
    make = (lambda seed: resonance_rig(seed=seed, zeta=0.005, f_mode=11.0))
    rig = (make, default_target_for(make(0).response_channels).data)
    broyden = replace(DEFAULT, model=replace(DEFAULT.model, broyden=True))
    mine, updated, classical = _playouts(rig, 0, [CampaignConfig(), CampaignConfig(qnilc=broyden),
                                                  CampaignConfig(method="classical", gain=0.625)], 12)
    assert mine is not None and classical is not None and mine < classical, (mine, classical)
    assert updated is None or updated > mine, (updated, mine)


def test_a_campaign_with_every_part_in_force_resumes_from_any_checkpoint_as_the_uninterrupted_one(tmp_path):
    from conftest import Checkpoints, assert_resumes_as_uninterrupted
    make, target = _zoo("corner")
    cfg = CampaignConfig(identification_s=16.0, nfft=256, max_iterations=4, seed=0)
    saver = Checkpoints(tmp_path, cfg)
    whole = run_campaign(make(1, noise_pct=0.0), target, cfg, saver)
    memories = [load_state(p)[0].memory.slots for p in saver.paths]
    def seen(slot, key, test):
        return any(slot in m and m[slot].get(key) is not None and test(m[slot][key]) for m in memories)
    assert seen("nonlinearity-gate", "index", lambda v: np.max(v) > DEFAULT.part("nonlinearity-gate").threshold)
    assert seen("window-gains", "gain", lambda v: np.any(v != 1.0))
    assert seen("channel-gains", "ratio", lambda v: np.any(v != 1.0))
    assert seen("band-channel-gains", "gain", lambda v: np.any(v != 1.0))
    assert seen("initial-shape", "shape_lines", lambda v: np.any(v != 0.0))
    assert_resumes_as_uninterrupted(lambda: make(1, noise_pct=0.0), target, saver.paths[2:-1], whole)


def test_a_campaign_with_contact_windows_in_force_resumes_from_any_checkpoint(tmp_path):
    from conftest import Checkpoints, assert_resumes_as_uninterrupted
    make, target = _suspension(rebound_gap=0.025)
    cfg = CampaignConfig(identification_s=16.0, nfft=256, max_iterations=3, seed=0)
    saver = Checkpoints(tmp_path, cfg)
    whole = run_campaign(make(1, noise_pct=0.0), target, cfg, saver)
    scales = [load_state(p)[0].memory.slots.get("contact-windows", {}).get("scale") for p in saver.paths]
    assert any(s is not None and np.any(s < 1.0) for s in scales)          # the windows were in force
    assert_resumes_as_uninterrupted(lambda: make(1, noise_pct=0.0), target, saver.paths[2:-1], whole)
