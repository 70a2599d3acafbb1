"""What iterate wires around the recorder over ROS: the rig's status, the wire and an interlock."""
from __future__ import annotations

import io
import json
from dataclasses import replace

import numpy as np
import pytest

from conftest import road_like_target

pytest.importorskip("rig_msgs.msg")


@pytest.mark.slow
def test_the_recording_over_ros_logs_the_wire_and_an_interlock(ros, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.parameter import Parameter
    from ilc_drivefile.core.campaign import run_campaign
    from ilc_drivefile.core.records import TimeHistory
    from ilc_drivefile.core.campaign import Observers
    from ilc_drivefile.node import IlcNode
    from ilc_drivefile.recording import CampaignRecording
    from ilc_drivefile.rundir import RunDirectory
    from rig_sim.node import RigSimNode

    target = road_like_target(4.0)
    peak = np.abs(target).max(axis=0)
    ros.add(RigSimNode(context=ros.context, parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("response_limits", value=[float(v) for v in 0.6 * peak])]))
    ilc = ros.add(IlcNode(context=ros.context, parameter_overrides=[Parameter("report_every_iteration", value=False), Parameter("gain", value=1.0)]))
    info = ilc.rig.wait_for_rig(10.0)
    th = TimeHistory(data=target, sample_rate=info.sample_rate, channel_names=tuple(info.response_channels),
                     units=tuple(info.response_units))
    cfg = replace(ilc.settings.config, method="classical", identification_s=16.0, identification_level=0.005, nfft=256)
    out = io.StringIO()
    recording = CampaignRecording(ilc, RunDirectory(tmp_path), th, info, out=out)
    result = run_campaign(ilc.rig, target, cfg, Observers(*recording.observers))
    assert result.failed and "tripped" in result.stop_reason
    extra = recording.close(result)
    assert recording.close(result) is extra             # idempotent
    json.dumps(extra, allow_nan=False)
    assert out.getvalue() == ""                         # not a terminal: no progress line
    assert extra["file"] == "campaign.mcap" and "error" not in extra
    msgs: dict[str, list] = {}
    with open(tmp_path / "campaign.mcap", "rb") as fh:
        for _, ch, _, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            msgs.setdefault(ch.topic, []).append(m)
    wire = [m.id for m in msgs["/rig/drive"]]
    logged = [m.id for m in msgs["/campaign/drive"]]
    assert logged == wire[:len(logged)] and len(wire) == len(logged) + 1   # the tripped one: wire only
    assert all(m.rig_name == info.name for m in msgs["/campaign/drive"])
    tripped = msgs["/rig/playout_result"][-1]
    assert tripped.result == 1 and len(tripped.response.channels[0].samples) > 0   # its only copy
    assert all(len(c.samples) == 0 for m in msgs["/rig/drive"][:-1] for c in m.channels)
    assert msgs["/rig/status"]
    events = [json.loads(m.data) for m in msgs["/campaign/events"]]
    trip = [e for e in events if e["event"] == "interlock" and e["source"] == "rig/playout_result"]
    assert trip and trip[0]["drive_id"] == wire[-1]
    closed = [e for e in events if e["event"] == "campaign_closed"]
    assert closed and closed[0]["failed"] is True
    failed = [e for e in events if e["event"] == "playout_failed"]
    assert failed and failed[0]["drive_id"] == wire[-1]
