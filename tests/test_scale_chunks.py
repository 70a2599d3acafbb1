"""Records too large for one message: pieces (rig_contract.chunks) and the rig contract with them.

Splitting and reassembly in any order, repeated pieces, missing and contradicting pieces with
a clear error; small records stay one message; over ROS (rig_sim and the ILC's rig client on
one executor) a drive and its response cross in pieces and equal the rig's own playout.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("rig_msgs.msg")

from rig_contract import chunks  # noqa: E402
from rig_contract.chunks import ChunkAssembler, ChunkError, PieceBox, chunk_messages, needs_chunks  # noqa: E402

RNG = np.random.default_rng(3)
NAMES = ["Fx", "Fy", "Fz"]


def _pieces(data, record_id="d-1", chunk_bytes=8 * 3 * 100, **kw):
    return list(chunk_messages(data, sample_rate=256.0, names=NAMES, units=["N"] * 3, kind="drive",
                               purpose="iteration", iteration=2, record_id=record_id, rig_name="rig",
                               chunk_bytes=chunk_bytes, **kw))


def test_a_record_in_pieces_is_reassembled_in_any_order_and_repeats_are_ignored():
    x = RNG.standard_normal((1050, 3))
    pieces = _pieces(x)
    assert len(pieces) == 11 and [p.index for p in pieces] == list(range(11))
    assert all(p.count == 11 and p.total_samples == 1050 for p in pieces)
    assert sum(len(p.part.channels[0].samples) for p in pieces) == 1050
    order = RNG.permutation(len(pieces))
    asm = ChunkAssembler()
    done = None
    for k, i in enumerate(order):
        out = asm.add(pieces[i])
        if k < len(order) - 1:
            assert out is None
            assert asm.add(pieces[i]) is None                 # a repeated piece (a retry) changes nothing
        else:
            done = out
    assert done is not None and done.record_id == "d-1" and done.names == NAMES and done.iteration == 2
    np.testing.assert_array_equal(done.data, x)
    np.testing.assert_array_equal(chunks.Assembled.message(done).channels[1].samples, x[:, 1])
    assert asm.missing("d-1") is None                          # forgotten once complete


def test_missing_pieces_are_named():
    pieces = _pieces(RNG.standard_normal((1050, 3)))
    asm = ChunkAssembler()
    for p in pieces:
        if p.index not in (3, 7):
            asm.add(p)
    assert asm.missing("d-1") == [3, 7]
    assert asm.describe_missing("d-1") == "pieces 3, 7 of 11 missing (2 of 11)"
    assert asm.describe_missing("other") == "no piece arrived"
    box = PieceBox(prefix="d-")
    for p in pieces[:-1]:
        box.add(p)
    box.add(_pieces(np.zeros((10, 3)), record_id="x-9", chunk_bytes=8 * 3 * 4)[0])    # not ours: ignored
    assert box.wait("d-1", idle_s=0.2) is None
    assert box.describe_missing("d-1") == "pieces 10 of 11 missing (1 of 11)"
    box.add(pieces[-1])
    assert box.wait("d-1", idle_s=0.2).data.shape == (1050, 3)


@pytest.mark.parametrize("spoil,match", [
    (lambda p: setattr(p, "count", 12), "says 12 pieces"),
    (lambda p: setattr(p, "first_sample", 1000), "beyond total_samples"),
    (lambda p: setattr(p.part.channels[0], "name", "Mz"), "has channels"),
    (lambda p: setattr(p.part, "sample_rate", 512.0), "sample_rate"),
    (lambda p: setattr(p, "index", 40), "outside 0..10"),
])
def test_a_piece_that_contradicts_its_record_is_refused_and_drops_it(spoil, match):
    pieces = _pieces(RNG.standard_normal((1050, 3)))
    asm = ChunkAssembler()
    asm.add(pieces[0])
    spoil(pieces[1])
    with pytest.raises(ChunkError, match=match):
        asm.add(pieces[1])
    assert asm.missing("d-1") is None


def test_a_repeated_index_with_other_samples_and_short_records_are_refused():
    pieces = _pieces(RNG.standard_normal((1050, 3)))
    asm = ChunkAssembler()
    asm.add(pieces[2])
    pieces[2].first_sample = 0
    with pytest.raises(ChunkError, match="piece 2 repeated"):
        asm.add(pieces[2])
    short = _pieces(RNG.standard_normal((1050, 3)))
    for p in short:
        p.total_samples = 1100
    asm = ChunkAssembler()
    for p in short[:-1]:
        asm.add(p)
    with pytest.raises(ChunkError, match="hold 1050 samples, not total_samples 1100"):
        asm.add(short[-1])
    huge = _pieces(RNG.standard_normal((10, 3)))[0]
    huge.total_samples = 2 ** 32 - 1
    huge.count = 10 ** 6
    with pytest.raises(ChunkError, match="more than"):
        ChunkAssembler().add(huge)


def test_only_records_above_the_piece_size_are_split_and_few_are_held_at_once():
    assert not needs_chunks(np.zeros((5888, 3)))                   # the default target's drives: one message
    assert needs_chunks(np.zeros((921600, 24)))                    # 24 x 30 min at 512 Hz: 177 MB
    assert chunks.chunk_rows(24) * 24 * 8 <= chunks.CHUNK_BYTES
    asm = ChunkAssembler(max_pending=2)
    for rid in ("a", "b", "c"):
        asm.add(_pieces(np.zeros((1050, 3)), record_id=rid)[0])
    assert asm.dropped == ["a"] and asm.missing("a") is None and asm.missing("c") == list(range(1, 11))


@pytest.mark.slow
def test_a_drive_and_its_response_cross_ros_in_pieces(ros, monkeypatch):
    """rig_sim and the rig client with a small piece size: both directions in pieces, the
    response equal to the rig model's own playout; a small drive still one message."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from ilc_drivefile.ros_rig import RosRig
    from rig_sim.core.registry import make_rig
    from rig_sim.node import RigSimNode

    monkeypatch.setattr(chunks, "CHUNK_BYTES", 8 * 3 * 256)       # 256 samples of 3 channels
    ros.add(RigSimNode(context=ros.context, parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("noise_pct", value=0.0), Parameter("block_size", value=512)]))
    node = ros.add(Node("scale_client", context=ros.context))
    rig = RosRig(node, response_timeout_s=20.0)
    rig.wait_for_rig(10.0)
    deadline = time.monotonic() + 10.0
    while rig.pub_drive_chunks.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    drive = np.zeros((3000, 3))
    drive[:, 0] = 500.0 * np.sin(np.linspace(0, 30 * np.pi, 3000)) * np.hanning(3000)
    drive[:, 2] = 2.0 * np.sin(np.linspace(0, 11 * np.pi, 3000)) * np.hanning(3000)
    seen = []
    rig.on_result = lambda msg, result: seen.append((len(msg.channels[0].samples),
                                                     len(result.response.channels[0].samples)))
    y = rig.play(drive, purpose="iteration", iteration=1)
    np.testing.assert_allclose(y, make_rig("linear", noise_pct=0.0).play(drive), rtol=0, atol=1e-9)
    assert seen == [(0, 0)]                                        # both went in pieces
    small = rig.play(drive[:200], purpose="iteration", iteration=2)
    np.testing.assert_allclose(small, make_rig("linear", noise_pct=0.0).play(drive[:200]), rtol=0, atol=1e-9)
    assert seen[-1] == (200, 200)                                  # one message each way
