"""The N-channel linear rig (``make_rig("linear", channels=N)``): shapes, conditioning, weak
coupling, its FRF is what it plays, block-wise == one call, 3 channels is the benign rig, and
the node's ``channels`` parameter."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter

from rig_sim.core.published import benign_linear_rig
from rig_sim.core.registry import make_rig
from rig_sim.core.scaled_linear import MultiChannelLinearRig, coupling_matrix


def drive(n: int, channels: int, seed: int = 1) -> np.ndarray:
    x = np.random.default_rng(seed).standard_normal((n, channels)) * 1000.0
    return x * np.clip(np.minimum(np.arange(n), n - 1 - np.arange(n)) / 64.0, 0, 1)[:, None]


@pytest.mark.parametrize("channels", [1, 6, 24])
def test_shapes_names_and_the_sample_rate_keyword(channels):
    rig = make_rig("linear", channels=channels, sample_rate=512.0)
    assert isinstance(rig, MultiChannelLinearRig) and rig.name == "linear" and rig.sample_rate == 512.0
    assert rig.drive_channels == [f"drive_{i:02d}" for i in range(1, channels + 1)]
    assert rig.response_channels == [f"response_{i:02d}" for i in range(1, channels + 1)]
    assert rig.drive_limits.shape == rig.response_limits.shape == (channels,)
    y = rig.play(drive(2048, channels))
    assert y.shape == (2048, channels) and np.all(np.isfinite(y))


def test_three_channels_is_todays_benign_rig():
    d = drive(1024, 3) * np.array([1.0, 1.0, 0.01])
    np.testing.assert_array_equal(make_rig("linear", seed=4).play(d), benign_linear_rig(seed=4).play(d))
    assert make_rig("linear", channels=3).drive_channels == ["drive_Fx", "drive_Fy", "drive_Z"]
    with pytest.raises(ValueError, match="channels"):
        make_rig("linear", channels=0)


@pytest.mark.parametrize("channels", [6, 24])
def test_well_conditioned_with_weak_coupling(channels):
    rig = make_rig("linear", channels=channels, sample_rate=512.0)
    f = np.linspace(0.0, 0.49 * rig.sample_rate, 300)
    g = rig.frequency_response(f)
    sv = np.linalg.svd(g, compute_uv=False)
    assert (sv[:, 0] / sv[:, -1]).max() < 3.5
    diag = np.abs(np.einsum("fii->fi", g))
    off = np.abs(g).sum(axis=2) - diag
    band = f <= 50.0
    assert np.all(off[band] < 0.45 * diag[band])               # every row diagonally dominant in the band
    c = coupling_matrix(channels)
    assert np.all(np.diag(c) == 0) and np.abs(c).max() <= 0.04 and np.abs(c).sum(axis=1).max() <= 0.3 + 1e-12
    np.testing.assert_array_equal(coupling_matrix(channels), c)   # the same plant every time


def test_it_plays_its_frequency_response():
    rig = make_rig("linear", channels=5, noise_pct=0.0)
    n = 4096
    t = np.arange(3 * n) / rig.sample_rate
    k = 7 * 16                                                  # line at 7 * 16 * fs / n = 7 Hz
    f0 = k * rig.sample_rate / n
    d = np.zeros((3 * n, 5))
    d[:, 2] = 100.0 * np.sin(2 * np.pi * f0 * t)
    y = rig.play(d)[-n:]
    Y = np.fft.rfft(y, axis=0)[k]
    U = np.fft.rfft(d[-n:, 2])[k]
    np.testing.assert_allclose(Y / U, rig.frequency_response([f0])[0, :, 2], rtol=1e-6, atol=1e-9)


def test_blockwise_equals_one_call():
    d = drive(3000, 8)
    one = make_rig("linear", channels=8, seed=2).play(d)
    playout = make_rig("linear", channels=8, seed=2).start_playout(d)
    blocks = []
    while not playout.done:
        blocks.append(playout.advance(333))
    np.testing.assert_allclose(np.concatenate(blocks), one, rtol=1e-12, atol=1e-9)


def test_the_node_parameter_makes_and_checks_the_channel_count(ros):
    from rig_sim.node import RigSimNode
    from rig_sim.node_params import ParameterError
    node = ros.add(RigSimNode(context=ros.context, node_name="rig_n", parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("channels", value=6)]))
    assert node.model.drive_channels == [f"drive_{i:02d}" for i in range(1, 7)]
    full = ros.add(RigSimNode(context=ros.context, node_name="rig_v", parameter_overrides=[
        Parameter("rig", value="full_vehicle")]))
    assert len(full.model.drives) == 12
    for params, words in (([Parameter("rig", value="linear"), Parameter("channels", value=0)], "must be 1..64"),
                          ([Parameter("rig", value="suspension"), Parameter("channels", value=5)], "fixed")):
        with pytest.raises(ParameterError, match=words):
            RigSimNode(context=ros.context, node_name="rig_bad", parameter_overrides=params)


def test_the_node_parameter_sets_the_linear_rigs_sample_rate(ros):
    """``sample_rate:=512`` for the N-channel scale runs (a 512 Hz target needs a 512 Hz rig);
    refused for a rig whose rate is its own, and out of range."""
    from rig_sim.node import RigSimNode
    from rig_sim.node_params import ParameterError
    node = ros.add(RigSimNode(context=ros.context, node_name="rig_fs", parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("channels", value=4), Parameter("sample_rate", value=512)]))
    assert node.model.sample_rate == 512.0 and len(node.model.drives) == 4
    default = ros.add(RigSimNode(context=ros.context, node_name="rig_fs0", parameter_overrides=[
        Parameter("rig", value="linear")]))
    assert default.model.sample_rate == 256.0
    for params, words in (([Parameter("rig", value="linear"), Parameter("sample_rate", value=-5.0)], "sample_rate"),
                          ([Parameter("rig", value="linear"), Parameter("sample_rate", value=1e6)], "1..8192"),
                          ([Parameter("rig", value="suspension"), Parameter("sample_rate", value=512.0)],
                           "applies to rig linear")):
        with pytest.raises(ParameterError, match=words):
            RigSimNode(context=ros.context, node_name="rig_bad_fs", parameter_overrides=params)
