"""Every drive the campaign plays or writes starts and ends at exactly zero, whatever the preset.

A step made in the frequency domain after the taper (band, complex and window gains) used to
leave the drive a few newtons off zero at both ends (the default's drive_final.csv started at
(-3.5 N, 2.2 N, -0.10 mm)); :func:`~ilc_drivefile.core.campaign.driveends.zero_ends` in the
runner takes them back before every playout.
"""
from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest

from helpers.inprocess import ModelRig
from ilc_drivefile.core.campaign import QNILC_PRESETS, CampaignConfig, Observer, identify, run_campaign
from ilc_drivefile.core.campaign.context import make_context
from ilc_drivefile.core.campaign.driveends import ends_are_zero, zero_ends

METHODS = ["classical"] + sorted(QNILC_PRESETS)


class PlayedDrives(Observer):
    def __init__(self) -> None:
        self.drives: list[tuple[str, int, np.ndarray]] = []

    def playout_started(self, purpose: str, iteration: int, drive: np.ndarray) -> None:
        self.drives.append((purpose, iteration, np.array(drive)))


def _config(method: str) -> CampaignConfig:
    base = CampaignConfig(max_iterations=3, tolerance_pct=0.01)     # iterate: never stop early
    if method == "classical":
        return replace(base, method="classical", gain=0.5)
    return replace(base, method="qnilc", qnilc=QNILC_PRESETS[method])


@pytest.fixture(scope="module")
def corner():
    """The default rig (the suspension corner), its default target and one identification."""
    from ilc_drivefile.core.targets import default_target_for
    from rig_sim.core.registry import make_rig

    def rig():
        return make_rig("suspension", seed=1)

    target = default_target_for(rig().response_channels).data
    return rig, target, identify(rig(), CampaignConfig())


@pytest.mark.parametrize("method", METHODS)
def test_every_played_drive_starts_and_ends_at_exactly_zero(corner, method):
    make, target, estimate = corner
    seen = PlayedDrives()
    result = run_campaign(make(), target, _config(method), seen, estimate=estimate)
    assert not result.failed, result.stop_reason
    assert len(seen.drives) >= 3, [d[:2] for d in seen.drives]          # initial and at least two more
    for purpose, k, drive in seen.drives:
        assert np.all(drive[0] == 0.0) and np.all(drive[-1] == 0.0), (method, purpose, k, drive[0], drive[-1])
    assert ends_are_zero(result.final_drive)
    assert np.max(np.abs(result.final_drive)) > 100.0                    # a real drive, not zeros


def test_the_default_preset_was_off_zero_without_the_boundary(corner, monkeypatch):
    """What the boundary undoes: the default's steps (complex band gains after the taper) end
    off zero; with the boundary taken out the played drives do too."""
    import ilc_drivefile.core.campaign.runner as runner
    make, target, estimate = corner
    seen = PlayedDrives()
    monkeypatch.setattr(runner, "zero_ends", lambda drive, taper: drive)
    run_campaign(make(), target, _config("complex-band"), seen, estimate=estimate)
    ends = np.array([np.abs(np.r_[d[0], d[-1]]).max() for p, _, d in seen.drives if p != "initial"])
    assert ends.max() > 1e-3, ends


def _record(n: int = 2048, lead: int = 256, channels: int = 3) -> tuple[np.ndarray, np.ndarray]:
    cfg = CampaignConfig()
    ctx = make_context(np.ones((n - 2 * lead, channels)), replace(cfg, lead_s=lead / 256.0), 256.0)
    rng = np.random.default_rng(3)
    drive = rng.standard_normal((ctx.num_samples, channels)) * ctx.taper[:, None]
    drive += np.array([3.5, -2.2, 0.1])[None, :channels] * (1.0 - ctx.taper[:, None])    # off zero at the ends
    drive[-1] = [-3.3, 1.1, -0.11][:channels]
    return drive, ctx.taper


def test_zero_ends_is_exact_smooth_local_and_idempotent():
    drive, taper = _record()
    out = zero_ends(drive, taper)
    assert np.all(out[0] == 0.0) and np.all(out[-1] == 0.0)
    section = taper == 1.0
    np.testing.assert_array_equal(out[section], drive[section])          # the target section untouched
    change = np.abs(out - drive)
    assert np.all(change <= np.maximum(np.abs(drive[0]), np.abs(drive[-1]))[None, :] + 1e-12)   # bounded by the ends
    assert np.max(np.abs(np.diff(out - drive, axis=0))) < 0.05           # faded along the taper, no new step
    assert zero_ends(out, taper) is out                                  # already zero: returned as it is


def test_a_tapered_drive_is_returned_unchanged():
    drive, taper = _record()
    tapered = drive * taper[:, None]
    assert zero_ends(tapered, taper) is tapered


def _method_parameters(method: str) -> list:
    from rclpy.parameter import Parameter
    if method == "classical":
        return [Parameter("method", value="classical"), Parameter("gain", value=0.5)]
    return [Parameter("method", value="qnilc"), Parameter("variant", value=method)]


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_iterate_writes_drive_final_and_every_iteration_drive_with_zero_ends(tmp_path, method):
    """A campaign of every preset (and classical) through run_iterate (in-process rig: the suspension
    corner, two iterations): drive_final.csv and .drv, and every drive_kNN, start and end at exactly 0
    on every channel."""
    import rclpy
    from rclpy.parameter import Parameter

    from conftest import next_domain_id
    from ilc_drivefile.core.files import read_time_history
    from ilc_drivefile.iterate import ExitCode, run_iterate
    from ilc_drivefile.node import IlcNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=next_domain_id())
    node = None
    try:
        node = IlcNode(context=context, parameter_overrides=[
            Parameter("output_dir", value=str(tmp_path)), Parameter("save_iteration_drives", value=True),
            Parameter("max_iterations", value=2), Parameter("tolerance_pct", value=0.01),
            Parameter("target_band_filter", value=True),   # 0.01 % is below the target's floor
            *_method_parameters(method)])
        node.rig = ModelRig("suspension", name="corner", seed=2)
        out, err = io.StringIO(), io.StringIO()
        code = run_iterate(node, out, err=err)
        assert code in (ExitCode.CONVERGED, ExitCode.NOT_CONVERGED), err.getvalue()
    finally:
        if node is not None:
            node.destroy_node()
        context.try_shutdown()
    run = tmp_path / "latest"
    written = sorted(run.glob("drive_*.csv")) + sorted(run.glob("drive_*.drv"))
    assert {p.name for p in written} >= {"drive_final.csv", "drive_final.drv", "drive_k00.csv", "drive_k00.drv"}
    for path in written:
        data = read_time_history(path).data
        assert np.all(data[0] == 0.0) and np.all(data[-1] == 0.0), (path.name, data[0], data[-1])
        assert np.max(np.abs(data)) > 100.0
