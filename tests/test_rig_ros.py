"""rig_sim over ROS in one process (each test its own Context and domain): addressing by
rig_name, the abort service, the status heartbeat and diagnostics, namespaces."""
from __future__ import annotations

import time

import numpy as np
from rclpy.parameter import Parameter

from helpers.rigclient import FS, RigClient, sine_drive, wait_for


def test_two_rigs_on_one_domain_play_only_the_drives_addressed_to_them(ros):
    from rig_msgs.msg import PlayoutResult
    from rig_sim.node import RigSimNode
    rig_a = ros.add(RigSimNode(context=ros.context, node_name="rig_a", parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("rig_name", value="rig_a")]))
    rig_b = ros.add(RigSimNode(context=ros.context, node_name="rig_b", parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("rig_name", value="rig_b")]))
    client = RigClient(ros)
    client.wait_rig(subscribers=2)
    assert wait_for(lambda: {s.rig_name for s in client.status} == {"rig_a", "rig_b"})
    d = sine_drive(0.5)
    client.send(d, drive_id="for-b", rig_name="rig_b")
    client.send(d, drive_id="for-nobody", rig_name="")
    client.send(d, drive_id="for-c", rig_name="rig_c")
    res = client.result("for-b")
    assert res.result == PlayoutResult.RESULT_COMPLETED and res.response.rig_name == "rig_b"
    assert res.response.id == "for-b" and res.samples_played == d.shape[0]
    client.send(d, drive_id="for-a", rig_name="rig_a")
    assert client.result("for-a").response.rig_name == "rig_a"
    time.sleep(0.5)                                  # every rig has seen every drive by now
    assert len(client.answers("for-b")) == 1 and len(client.answers("for-a")) == 1
    assert client.answers("for-nobody") == [] and client.answers("for-c") == []
    assert rig_a.controller.snapshot().playouts_completed == 1
    assert rig_b.controller.snapshot().playouts_completed == 1


def test_abort_service_answers_aborted_to_the_drive_in_flight(ros):
    from rig_msgs.msg import PlayoutResult, RigStatus
    from rig_sim.node import RigSimNode
    ros.add(RigSimNode(context=ros.context, parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("real_time_factor", value=1.0),
        Parameter("block_size", value=32), Parameter("status_period_s", value=0.2)]))
    client = RigClient(ros)
    status = client.wait_rig()
    assert status.rig_name == "linear"
    idle = client.call(client.abort_client)
    assert not idle.success and "nothing to abort" in idle.message
    n = int(8 * FS)                                  # 8 s in real time
    client.send(sine_drive(8.0), drive_id="long", rig_name="linear")
    assert wait_for(lambda: len(client.blocks) >= 4)           # playing, streaming as it goes
    assert client.latest_status().state == RigStatus.STATE_PLAYING
    answer = client.call(client.abort_client)
    assert answer.success and "aborting drive 'long'" in answer.message
    res = client.result("long", timeout=5.0)
    assert res.result == PlayoutResult.RESULT_ABORTED
    assert 0 < res.samples_played < n and len(res.response.channels[0].samples) == res.samples_played
    assert "ramped to zero" in res.reason
    assert wait_for(lambda: client.latest_status().state == RigStatus.STATE_IDLE)
    # the ramp was streamed too: the last block ends past the samples played
    assert wait_for(lambda: client.blocks[-1].first_sample + len(client.blocks[-1].channels[0].samples)
                    == res.samples_played + 64)


def test_status_heartbeat_diagnostics_and_kernel(ros):
    from rig_sim.node import RigSimNode
    node = ros.add(RigSimNode(context=ros.context, parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("status_period_s", value=0.1),
        Parameter("noise_pct", value=0)]))                     # an integer for a float is that float
    assert node.settings.noise_pct == 0.0 and node.model.noise_rms.max() == 0.0
    client = RigClient(ros)
    client.wait_rig()
    n0 = len(client.status)
    assert wait_for(lambda: len(client.status) >= n0 + 5, 5.0)   # published every status_period_s
    assert wait_for(lambda: bool(client.diagnostics))
    values = {kv.key: kv.value for kv in client.diagnostics[-1].status[0].values}
    assert values["kernel"] == node.backend == node.model.backend and values["model"] == "linear"
    st = client.latest_status()
    assert list(st.drive_channels) == node.model.drive_channels and st.sample_rate == FS


def test_namespace_moves_the_topics_and_names_the_rig(ros):
    from rig_msgs.msg import PlayoutResult
    from rig_sim.node import RigSimNode
    node = ros.add(RigSimNode(context=ros.context, namespace="/rig_a",
                              parameter_overrides=[Parameter("rig", value="linear")]))
    assert node.rig_name == "rig_a"
    assert node.pub_status.topic_name == "/rig_a/rig/status"
    client = RigClient(ros, namespace="/rig_a")
    assert client.wait_rig().rig_name == "rig_a"
    client.send(sine_drive(0.25), drive_id="ns1", rig_name="rig_a")
    res = client.result("ns1")
    assert res.result == PlayoutResult.RESULT_COMPLETED and res.response.rig_name == "rig_a"


def test_a_retried_drive_is_answered_again_without_playing(ros):
    from rig_sim.node import RigSimNode
    node = ros.add(RigSimNode(context=ros.context, parameter_overrides=[Parameter("rig", value="linear")]))
    client = RigClient(ros)
    client.wait_rig()
    d = sine_drive(0.5)
    client.send(d, drive_id="again", rig_name="linear")
    first = client.result("again")
    client.send(d, drive_id="again", rig_name="linear")
    assert wait_for(lambda: len(client.answers("again")) == 2)
    second = client.answers("again")[1]
    assert list(second.response.channels[0].samples) == list(first.response.channels[0].samples)
    assert node.controller.snapshot().playouts_completed == 1
