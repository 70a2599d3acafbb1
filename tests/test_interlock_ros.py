"""Interlocks end to end over ROS: a trip stops the playout, the rig reports it (result, status,
diagnostics), rejects drives until a reset, and the ILC side stops cleanly with the completed
iterations."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter

from helpers.rigclient import RigClient, sine_drive, wait_for


def test_trip_is_reported_drives_are_rejected_until_reset(ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    from rig_msgs.msg import PlayoutResult, RigStatus
    from rig_sim.node import RigSimNode
    ros.add(RigSimNode(context=ros.context, parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("response_limits", value=[50, 50, 50]),
        Parameter("status_period_s", value=0.2)]))            # integers for floats are accepted
    client = RigClient(ros)
    assert list(client.wait_rig().response_limits) == [50.0, 50.0, 50.0]
    client.send(sine_drive(2.0, amp=500.0), drive_id="trip", rig_name="linear")
    res = client.result("trip")
    assert res.result == PlayoutResult.RESULT_TRIPPED and res.channel in ("Fx_long", "Fy_lat", "Fz_vert")
    assert "response limit 50 N exceeded" in res.reason
    assert 0 < res.samples_played < 512 and len(res.response.channels[0].samples) == res.samples_played
    assert wait_for(lambda: client.latest_status().state == RigStatus.STATE_TRIPPED)
    st = client.latest_status()
    assert (st.channel, st.reason, st.drive_id) == (res.channel, res.reason, "trip")
    assert wait_for(lambda: any(s.level == DiagnosticStatus.ERROR and "tripped" in s.message
                                for d in client.diagnostics for s in d.status))
    client.send(np.zeros((64, 3)), drive_id="while-tripped", rig_name="linear")
    rejected = client.result("while-tripped")
    assert rejected.result == PlayoutResult.RESULT_REJECTED and "tripped" in rejected.reason
    answer = client.call(client.reset_client)
    assert answer.success and answer.message == "trip cleared"
    assert wait_for(lambda: client.latest_status().state == RigStatus.STATE_IDLE)
    assert wait_for(lambda: client.diagnostics[-1].status[0].level == DiagnosticStatus.OK)
    client.send(np.zeros((64, 3)), drive_id="after-reset", rig_name="linear")
    assert client.result("after-reset").result == PlayoutResult.RESULT_COMPLETED


@pytest.mark.slow
def test_campaign_stops_on_a_trip_with_the_completed_iterations(ros):
    """The ILC node against the default rig: its drives must carry the rig's name."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from ilc_drivefile.core.campaign import run_campaign
    from ilc_drivefile.core.targets import default_target
    from ilc_drivefile.node import IlcNode
    from ilc_drivefile.ros_rig import RigError
    from rig_msgs.msg import RigStatus
    from rig_sim.node import RigSimNode
    from std_srvs.srv import Trigger

    target = default_target().data
    peak = np.abs(target).max(axis=0)
    # limits above the identification level and the 10 % drive, below the full target: the
    # campaign on the default rig runs until an iteration drives a response over its limit
    ros.add(RigSimNode(context=ros.context, parameter_overrides=[
        Parameter("response_limits", value=[float(v) for v in 0.6 * peak]),
        Parameter("status_period_s", value=0.2)]))
    ilc = ros.add(IlcNode(context=ros.context, parameter_overrides=[
        Parameter("method", value="classical"), Parameter("gain", value=1.0),
        Parameter("identification_level", value=0.02), Parameter("response_timeout_s", value=10.0)]))
    diagnostics = []
    ilc.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    ilc.rig.wait_for_rig(10.0)
    result = run_campaign(ilc.rig, target, ilc.settings.config)
    assert result.failed
    assert "tripped on" in result.stop_reason and "response limit" in result.stop_reason, result.stop_reason
    assert [r.iteration for r in result.iterations] == [0]          # the initial playout is kept
    assert result.playouts["identification"] == 1 and result.playouts["initial"] == 1
    assert wait_for(lambda: ilc.rig.status is not None and ilc.rig.status.state == RigStatus.STATE_TRIPPED)
    assert ilc.rig.status.channel in ("Fx_long", "Fy_lat", "Fz_vert")
    assert ilc.rig.status.channel in result.stop_reason
    assert wait_for(lambda: any(st.level == DiagnosticStatus.ERROR and "tripped" in st.message
                                for d in diagnostics for st in d.status))
    with pytest.raises(RigError, match="tripped"):
        ilc.rig.play(np.zeros((256, 3)), purpose="iteration", iteration=9)
    client = ilc.create_client(Trigger, "rig/reset")
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert wait_for(future.done)
    assert future.result().success
    assert wait_for(lambda: ilc.rig.status.state == RigStatus.STATE_IDLE)
    y = ilc.rig.play(np.zeros((256, 3)), purpose="iteration", iteration=9)
    assert y.shape == (256, 3)


@pytest.mark.parametrize("overrides,name", [
    ({"rig": "linear", "drive_limits": [1.0, 2.0]}, "drive_limits"),
    ({"response_limits": [1.0, -2.0, 3.0]}, "response_limits"),
    ({"rig": "nonsense"}, "rig"),
    ({"seed": 1.5}, "seed"),
    ({"block_size": 0}, "block_size"),
])
def test_bad_parameters_raise_one_parameter_error(ros, overrides, name):
    from rig_sim.node import RigSimNode
    from rig_sim.node_params import ParameterError
    with pytest.raises(ParameterError) as exc:
        RigSimNode(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    assert exc.value.name == name and str(exc.value).startswith(f"parameter {name}: ")
    assert "\n" not in str(exc.value)
