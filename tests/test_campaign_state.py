"""The explicit campaign state: defaults agree with iterate, a checkpoint round-trips, a campaign
continued from any checkpoint ends exactly as an uninterrupted one, and a failing rig keeps
every completed iteration."""
from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from conftest import Checkpoints, road_like_target
from ilc_drivefile.core.campaign import (QNILC_PRESETS, CampaignConfig, CampaignError, CampaignState, Observer,
                                         load_state, run_campaign, save_state)
from rig_sim.core.published import benign_linear_rig
from rig_sim.core.registry import make_rig


def _small(**kw) -> CampaignConfig:
    return CampaignConfig(**{"identification_s": 16.0, "nfft": 256, **kw})


def test_campaign_config_defaults_are_iterates_defaults():
    from ilc_drivefile.parameters import PARAMETER_TABLE, settings_from_values
    cfg = CampaignConfig()
    assert settings_from_values({}).config == cfg
    assert cfg.method == PARAMETER_TABLE["method"].default == "qnilc"
    assert cfg.qnilc == QNILC_PRESETS[PARAMETER_TABLE["variant"].default]
    assert cfg.qnilc.step == PARAMETER_TABLE["step"].default
    assert cfg.band == (PARAMETER_TABLE["band_low_hz"].default, PARAMETER_TABLE["band_high_hz"].default)
    for name in ("gain", "max_iterations", "tolerance_pct", "initial_level", "identification_s",
                 "identification_level", "nfft", "seed"):
        assert getattr(cfg, name) == PARAMETER_TABLE[name].default, name


@pytest.mark.parametrize("method,preset", [("classical", None), ("qnilc", "fast"), ("qnilc", "paper"),
                                           ("qnilc", "complex-band"),
                                           ("qnilc", "adaptive")])
@pytest.mark.slow
def test_a_campaign_resumed_from_any_checkpoint_ends_as_the_uninterrupted_one(tmp_path, method, preset):
    target = road_like_target(seconds=6.0)
    cfg = _small(method=method, **({"qnilc": QNILC_PRESETS[preset]} if preset else {}), tolerance_pct=0.05,
                 max_iterations=4)
    saver = Checkpoints(tmp_path, cfg)
    whole = run_campaign(benign_linear_rig(noise_pct=0.0), target, cfg, saver)
    assert len(saver.paths) >= 4                  # identification, initial, and at least two more
    for path in saver.paths[:-1]:
        state, config, extra = load_state(path)
        assert config == cfg
        resumed = run_campaign(benign_linear_rig(noise_pct=0.0), target, config, state=state)
        assert [r.iteration for r in resumed.iterations] == [r.iteration for r in whole.iterations]
        for a, b in zip(resumed.iterations, whole.iterations):
            np.testing.assert_allclose(a.rms_error_pct, b.rms_error_pct, rtol=1e-9)
        np.testing.assert_allclose(resumed.final_drive, whole.final_drive, rtol=0, atol=1e-9)
        assert resumed.playouts == whole.playouts, path.name
        assert resumed.stop_reason == whole.stop_reason


def test_checkpoint_round_trip_keeps_every_field(tmp_path):
    cfg = _small(max_iterations=1)
    saver = Checkpoints(tmp_path, cfg)
    run_campaign(benign_linear_rig(), road_like_target(seconds=4.0), cfg, saver)
    state, config, extra = load_state(saver.paths[-1])
    again = tmp_path / "again.npz"
    save_state(again, state, config, extra)
    a, _, _ = load_state(again)
    assert extra == {"n": len(saver.paths) - 1}
    for f in fields(state):
        x, y = getattr(state, f.name), getattr(a, f.name)
        if f.name == "impedance":
            assert x is None and y is None        # the default never updates Z: not stored, rebuilt
        elif f.name == "estimate":
            np.testing.assert_array_equal(x.frf, y.frf)
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        elif f.name != "memory":
            assert x == y, f.name


def test_a_checkpoint_is_refused_when_it_is_not_one(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(ValueError, match="x.npz"):
        load_state(bad)


class NanAfter:
    """A rig whose third playout returns NaN in one channel."""

    def __init__(self, calls: int = 3) -> None:
        self.inner = benign_linear_rig()
        self.sample_rate = self.inner.sample_rate
        self.drive_limits = self.inner.drive_limits
        self.calls, self.limit = 0, calls

    def play(self, drive):
        self.calls += 1
        y = self.inner.play(drive)
        if self.calls == self.limit:
            y[100, 1] = np.nan
        return y


@pytest.mark.parametrize("bad", ["nan", "shape", "raise"])
def test_a_failing_rig_keeps_the_completed_iterations(bad):
    rig = NanAfter(4)
    if bad == "shape":
        rig.play = lambda drive, _p=rig.play: _p(drive)[:-5]  # type: ignore[method-assign]
        rig.limit = 0
    if bad == "raise":
        def play(drive, _p=rig.play):
            if rig.calls == 3:
                raise OSError("hydraulics off")
            return _p(drive)
        rig.play = play  # type: ignore[method-assign]
        rig.limit = 0
    res = run_campaign(rig, road_like_target(seconds=4.0), _small(method="classical", max_iterations=5))
    if bad == "shape":
        assert res.failed and "shape" in res.stop_reason and res.iterations == []
        return
    assert res.failed and res.failure.kind == "rig"
    assert [r.iteration for r in res.iterations] == [0, 1]
    assert res.final_drive is not None and res.final_response is not None
    assert ("non-finite" if bad == "nan" else "hydraulics off") in res.stop_reason


def test_configuration_errors_are_raised_before_anything_is_played():
    rig = NanAfter(100)
    target = road_like_target(seconds=4.0)
    with pytest.raises(CampaignError, match="identification_level"):
        run_campaign(rig, target, _small(identification_level=0.6))      # the noise would cross the limits
    with pytest.raises(CampaignError, match="identification_s"):
        run_campaign(rig, target, CampaignConfig(identification_s=2.0))   # fewer than 4 H1 segments
    with pytest.raises(CampaignError, match="channel 2 is all zero"):
        t = target.copy()
        t[:, 1] = 0
        run_campaign(rig, t, _small())
    for bad in ({"gain": float("nan")}, {"tolerance_pct": float("inf")}, {"max_iterations": -1}, {"seed": -1},
                {"band": (10.0, 5.0)}, {"nfft": 8}):
        with pytest.raises(CampaignError, match=next(iter(bad))):
            _small(**bad)
    assert rig.calls == 0


def test_memory_stays_flat_over_iterations():
    res = run_campaign(benign_linear_rig(), road_like_target(seconds=4.0), _small(method="classical",
                                                                                  max_iterations=4, tolerance_pct=1e-6))
    assert len(res.iterations) == 5
    assert all(r.drive is None and r.response is None for r in res.iterations[:-1])
    assert res.iterations[-1].drive is res.final_drive


def test_the_suspension_rig_default_campaign_is_the_documented_one():
    """CampaignConfig() on the default rig: the default QNILC reaches 1 % in 4 iterations, 5 playouts
    (5 and 6 before the window gains)."""
    from ilc_drivefile.core.campaign import identify
    from ilc_drivefile.core.targets import default_target
    est = identify(make_rig("suspension", seed=0), CampaignConfig())
    res = run_campaign(make_rig("suspension", seed=1), default_target().data, estimate=est)
    assert res.converged and res.converged_at == 4 and res.total_playouts == 5


def test_the_impedance_is_stored_only_where_the_method_updates_it(tmp_path):
    """The default (no Broyden update) leaves Z out of the checkpoint; a preset with the update
    stores it as updated; a campaign resumed from either ends exactly as the uninterrupted one."""
    target = road_like_target(seconds=4.0)
    for cfg, stored in ((_small(max_iterations=3, tolerance_pct=0.05), False),
                        (_small(max_iterations=3, tolerance_pct=0.05, qnilc=QNILC_PRESETS["fast"]), True)):
        assert cfg.updates_impedance is stored
        (tmp_path / str(stored)).mkdir()
        saver = Checkpoints(tmp_path / str(stored), cfg)
        whole = run_campaign(benign_linear_rig(noise_pct=0.0), target, cfg, saver)
        with np.load(saver.paths[2], allow_pickle=False) as npz:
            assert ("impedance.lines" in npz.files) is stored
        state, config, _ = load_state(saver.paths[2])
        assert state.phase == "iterate" and (state.impedance is not None) is stored
        resumed = run_campaign(benign_linear_rig(noise_pct=0.0), target, config, state=state)
        np.testing.assert_allclose(resumed.iterations[-1].rms_error_pct, whole.iterations[-1].rms_error_pct, rtol=1e-9)
        np.testing.assert_allclose(resumed.final_drive, whole.final_drive, rtol=0, atol=1e-9)
