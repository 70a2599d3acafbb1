"""Every message of a campaign record decodes with three independent standard readers: ``rosbags``
(strict about CDR lengths), ``mcap-ros2-support``'s decoder and Foxglove's own TypeScript decoders
(@mcap/core + @foxglove/rosmsg2-serialization, run with node), each skipped with a reason where it
cannot be installed.

The copies of rig/drive and rig/playout_result used to be serialized by rclpy with their samples
stripped: a message ending in an empty float64[] got 8 bytes of padding after it, and rosbags
refused every one of them ("CDR message size mismatch").
"""
from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest
from rclpy.parameter import Parameter

from conftest import REPO, road_like_target

JS = REPO / "tests" / "foxglove_js"


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    """A campaign's record made by iterate over ROS (rig_sim linear in the same process), and a record
    with a completed and a tripped playout result (whose samples are kept)."""
    from conftest import RosHarness
    from ilc_drivefile.iterate import EXIT_CONVERGED, run_iterate
    from ilc_drivefile.node import IlcNode
    from ilc_drivefile.record.writer import CampaignRecorder
    from rig_msgs.msg import Channel, PlayoutResult, RigStatus, TimeHistory
    from rig_sim.core.published import benign_linear_rig
    from rig_sim.node import RigSimNode

    root = tmp_path_factory.mktemp("decoders")
    ros = RosHarness()
    try:
        ros.add(RigSimNode(context=ros.context, parameter_overrides=[Parameter("rig", value="linear")]))
        ilc = ros.add(IlcNode(context=ros.context, parameter_overrides=[
            Parameter("output_dir", value=str(root / "runs")), Parameter("identification_s", value=32.0)]))
        out = io.StringIO()
        assert run_iterate(ilc, out, err=io.StringIO()) == EXIT_CONVERGED, out.getvalue()
    finally:
        ros.close()
    rig = benign_linear_rig()
    tripped = root / "tripped.mcap"
    rec = CampaignRecorder(tripped, campaign_id="trip", channel_names=rig.response_channels,
                           units=rig.response_units, drive_channels=rig.drive_channels, drive_units=rig.drive_units,
                           sample_rate=rig.sample_rate, target=road_like_target(2.0), parameters={"method": "qnilc"})
    rec.log_rig_status(RigStatus(rig_name="linear", state=RigStatus.STATE_IDLE))
    full = TimeHistory(id="x-0001-initial", rig_name="linear", sample_rate=256.0,
                       channels=[Channel(name="a", unit="N", samples=[1.0, 2.0]), Channel(name="b", unit="mm")])
    empty = TimeHistory(id="x-0003-iteration", channels=[])
    for result in (PlayoutResult(drive_id="x-0001-initial", result=PlayoutResult.RESULT_COMPLETED, response=full),
                   PlayoutResult(drive_id="x-0002-iteration", result=PlayoutResult.RESULT_TRIPPED, channel="Fz_vert",
                                 reason="|y| above limit", samples_played=2, response=full)):
        rec.log_playout_result(full, result)
    rec.log_playout_result(empty, PlayoutResult(drive_id="x-0003-iteration", result=PlayoutResult.RESULT_REJECTED,
                                                reason="no channels", response=empty))
    rec.close()
    return {"campaign": root / "runs" / "latest" / "campaign.mcap", "tripped": tripped}


def _counts(path: Path) -> Counter:
    from mcap.reader import make_reader
    with open(path, "rb") as fh:
        return Counter(ch.topic for _, ch, _ in make_reader(fh).iter_messages())


@pytest.mark.slow
@pytest.mark.parametrize("which", ["campaign", "tripped"])
def test_rosbags_decodes_every_message(records, which):
    pytest.importorskip("rosbags", reason="rosbags is not installed (requirements/python.txt has it)")
    from rosbags.highlevel import AnyReader
    decoded, failed = Counter(), {}
    with AnyReader([records[which]]) as reader:
        for conn, _, raw in reader.messages():
            try:
                reader.deserialize(raw, conn.msgtype)
                decoded[conn.topic] += 1
            except Exception as exc:      # what a strict reader says
                failed[conn.topic] = str(exc)
    assert not failed, failed
    assert decoded == _counts(records[which])
    assert decoded["/rig/drive"] >= 2 and decoded["/rig/playout_result"] == decoded["/rig/drive"]


@pytest.mark.parametrize("which", ["campaign", "tripped"])
def test_mcap_ros2_support_decodes_every_message(records, which):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    decoded = Counter()
    with open(records[which], "rb") as fh:
        for _, channel, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            decoded[channel.topic] += 1
            if channel.topic == "/rig/playout_result" and msg.result == 1:
                assert [list(c.samples) for c in msg.response.channels] == [[1.0, 2.0], []]   # kept when tripped
            elif channel.topic == "/rig/playout_result" and msg.result == 0:
                assert all(len(c.samples) == 0 for c in msg.response.channels)
    assert decoded == _counts(records[which])


def _foxglove_decoder(tmp_path_factory) -> Path:
    """A directory with decode_mcap.mjs and its pinned npm packages (installed once per machine)."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node/npm not installed: Foxglove's TypeScript decoders cannot run")
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ilc_drivefile" / "foxglove_js"
    want = (JS / "package.json").read_text()
    if not (cache / "node_modules").is_dir() or (cache / "package.json").read_text() != want:
        cache.mkdir(parents=True, exist_ok=True)
        (cache / "package.json").write_text(want)
        out = subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--no-package-lock"], cwd=cache,
                             capture_output=True, text=True, timeout=300)
        if out.returncode != 0:
            (cache / "package.json").unlink()
            pytest.skip(f"npm install of Foxglove's decoders failed: {out.stderr.strip().splitlines()[-1:]}")
    shutil.copy(JS / "decode_mcap.mjs", cache / "decode_mcap.mjs")
    return cache


@pytest.mark.slow
@pytest.mark.parametrize("which", ["campaign", "tripped"])
def test_foxglove_decoders_decode_every_message_with_no_trailing_bytes(records, which, tmp_path_factory):
    cache = _foxglove_decoder(tmp_path_factory)
    out = subprocess.run(["node", str(cache / "decode_mcap.mjs"), str(records[which])], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["complete"] and not report["errors"], report["errors"]
    topics = report["topics"]
    assert {t: v["decoded"] for t, v in topics.items()} == dict(_counts(records[which]))
    assert {t: v["trailing"] for t, v in topics.items() if v["trailing"]} == {}


def _messages():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rig_msgs.msg import Channel, IterationReport, PlayoutResult, RigStatus, SampleFrame, TimeHistory
    from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout, String
    head = Header(frame_id="rig")
    head.stamp.sec, head.stamp.nanosec = 12, 345
    full = TimeHistory(header=head, id="d-1", rig_name="r", kind=1, purpose=4, iteration=3, sample_rate=256.0,
                       channels=[Channel(name="a", unit="N", samples=[1.0, -2.5]), Channel(name="b", unit="mm")])
    return [
        RigStatus(), RigStatus(header=head, rig_name="x", drive_channels=["u"], drive_limits=[3.0], status_period=1.0),
        PlayoutResult(), PlayoutResult(drive_id="d-1", result=1, reason="trip", samples_played=2, response=full),
        TimeHistory(), full, IterationReport(channel_names=["a"], rms_error_pct=[1.5], accepted=True),
        IterationReport(), String(data="{\"event\": 1}"), String(),
        Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(label="f", size=2, stride=2)]),
                          data=[1.0, 2.0]), Float64MultiArray(),
        DiagnosticArray(header=head, status=[DiagnosticStatus(level=b"\x01", name="n", values=[KeyValue(key="k")])]),
        SampleFrame(),
    ]


def test_the_record_encoder_round_trips_through_rclpy_and_is_exact():
    """cdr.encode gives bytes rclpy decodes to the same message, never longer than rclpy's own, with
    zero padding (deterministic: the same message twice gives the same bytes)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from ilc_drivefile.record.cdr import encode
    for msg in _messages():
        ours = encode(msg)
        assert deserialize_message(ours, type(msg)) == msg, type(msg).__name__
        theirs = serialize_message(msg)
        assert len(ours) <= len(theirs) and len(theirs) - len(ours) < 16, (type(msg).__name__, len(ours), len(theirs))
        assert ours == encode(type(msg)(**{f: getattr(msg, f) for f in msg.get_fields_and_field_types()}))
