"""Steps where drive limits bind: the free drives leave the limited responses' error alone
(core/campaign/limitedchannels.py), and which responses count as limited."""
import numpy as np

from ilc_drivefile.core.campaign.limitedchannels import (FREE_SHARE, LimitedChannelsMemory, blocked_direction,
                                                         drives_at_limits, free_share)


def _mix(m: np.ndarray):
    return lambda x: x @ m.T          # a static Z: d = Z e sample by sample


def test_the_free_drives_step_leaves_out_the_limited_responses_error_and_the_limited_drives_keep_all_of_it():
    rng = np.random.default_rng(3)
    z = np.array([[1.0, 0.3, 0.1], [0.2, 1.0, 0.4], [0.1, 0.2, 1.0]])
    e = rng.standard_normal((64, 3))
    mem = LimitedChannelsMemory(drives=np.array([0.0, 1.0, 0.0]), responses=np.array([0.0, 1.0, 0.0]))
    d = blocked_direction(_mix(z), e.copy(), mem)
    full = e @ z.T
    without = e.copy()
    without[:, 1] = 0.0
    assert np.allclose(d[:, 1], full[:, 1])                    # the limited drive: all of Z e
    assert np.allclose(d[:, [0, 2]], (without @ z.T)[:, [0, 2]])  # the free ones: not response 1's error
    assert np.allclose(blocked_direction(_mix(z), e.copy(), None), full)
    assert np.allclose(blocked_direction(_mix(z), e.copy(), LimitedChannelsMemory()), full)


def test_a_response_is_limited_when_most_of_a_steps_answer_in_it_goes_through_limited_drives():
    """Two drives, response 0 driven mostly by drive 0, response 1 by drive 1 with a strong cross
    term from drive 0: with drive 0 at its limit, response 0 is limited (phi ~ 0), response 1 is not
    (phi ~ 1 with Z = G^-1: its own drive answers for it), whatever the drives' amplitudes."""
    lines = 9
    freqs = np.linspace(0.0, 40.0, lines)
    g = np.empty((lines, 2, 2), dtype=complex)
    g[:] = np.array([[1.0, 0.05], [0.6, 0.8]])
    z = np.linalg.inv(g)
    n = 256
    t = np.arange(n) / 100.0
    response = np.stack([np.sin(2 * np.pi * 5 * t), 3.0 * np.sin(2 * np.pi * 7 * t)], axis=1)
    record_freqs = np.fft.rfftfreq(n, 0.01)[:102]
    phi = free_share(g, z, freqs, record_freqs, response, np.array([True, False]))
    assert phi[0] < 0.1 and phi[1] > 0.9, phi
    assert np.all((phi < FREE_SHARE) == np.array([True, False]))
    assert np.allclose(free_share(g, z, freqs, record_freqs, response, np.array([False, False])), 1.0)


def test_a_drive_is_at_its_limit_when_its_peak_reaches_it():
    drive = np.array([[0.5, -1.0, 0.2], [0.9999, 0.3, -0.1]])
    assert drives_at_limits(drive, np.array([1.0, 1.0, 1.0])).tolist() == [True, True, False]


def test_a_limited_campaign_resumed_from_any_checkpoint_ends_as_the_uninterrupted_one(tmp_path):
    """The limited channels are in the checkpointed state: a campaign whose drive limits bind,
    continued from any checkpoint, plays and ends exactly as the uninterrupted one."""
    from conftest import Checkpoints
    from ilc_drivefile.core.campaign import CampaignConfig, identify, load_state, run_campaign
    from rig_sim.core.envelope import EnvelopeCase
    case = EnvelopeCase(name="t", sample_rate=512.0, band=(0.25, 120.0), seconds=8.0, channels=3, response_unit=1000.0,
                        drive_unit=1.0, loop_ratio=np.array([0.7, 0.9, 1.1]), loop_damping=np.array([0.5, 0.6, 0.45]),
                        coupling=0.15, structure_seed=3, noise_pct=0.0, limit_share=0.005, limited_channels=0.67)
    target = case.target()
    cfg = CampaignConfig(band=case.band, max_iterations=4)
    est = identify(case.make(0), cfg)
    saver = Checkpoints(tmp_path, cfg)
    whole = run_campaign(case.make(1), target, cfg, saver, estimate=est)
    state, _, _ = load_state(saver.paths[-1])
    slot = state.memory.slots.get("limited-channels")
    assert slot is not None and slot["drives"] is not None and slot["responses"] is not None, slot
    for path in saver.paths[1:-1]:
        state, config, _ = load_state(path)
        resumed = run_campaign(case.make(1), target, config, state=state)
        np.testing.assert_allclose(resumed.final_drive, whole.final_drive, rtol=0, atol=1e-9)
        assert resumed.playouts == whole.playouts, path.name
        assert resumed.stop_reason == whole.stop_reason
