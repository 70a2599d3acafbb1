"""rig_sim and the ILC node in one process on one rclpy executor (no launch)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from rclpy.parameter import Parameter

from helpers.inprocess import ModelRig


@pytest.mark.slow
def test_classical_gain_half_lowers_every_channel_monotonically(ros):
    """The default rig and the embedded target, over ROS topics, on one executor."""
    from ilc_drivefile.core.campaign import run_campaign
    from ilc_drivefile.core.targets import default_target
    from ilc_drivefile.node import IlcNode
    from rig_sim.node import RigSimNode

    rig_node = ros.add(RigSimNode(context=ros.context, parameter_overrides=[Parameter("seed", value=3)]))
    ilc = ros.add(IlcNode(context=ros.context, parameter_overrides=[Parameter("report_every_iteration", value=False),
        Parameter("method", value="classical"), Parameter("gain", value=0.5), Parameter("max_iterations", value=5)]))
    info = ilc.rig.wait_for_rig(10.0)
    assert info.response_channels == rig_node.model.response_channels
    target = default_target()
    cfg = replace(ilc.settings.config, tolerance_pct=1e-6)   # do not stop early: five iterations are checked
    result = run_campaign(ilc.rig, target.data, cfg)
    assert not result.failed, result.stop_reason
    errors = np.array([r.rms_error_pct for r in result.iterations])
    assert errors.shape == (6, 3)       # initial + five iterations, three channels
    assert errors[0].min() > 80         # the 10 % initial drive leaves ~90 % error
    steps = np.diff(errors, axis=0)
    assert np.all(steps < 0), f"not monotonic:\n{errors.round(2)}"
    assert result.playouts == {"identification": 1, "initial": 1, "estimating": 0, "iteration": 5, "rejected": 0}


@pytest.mark.slow
def test_qnilc_reaches_tolerance_on_the_default_rig_over_ros(ros):
    from ilc_drivefile.core.campaign import run_campaign
    from ilc_drivefile.core.targets import default_target
    from ilc_drivefile.node import IlcNode
    from rig_sim.node import RigSimNode

    ros.add(RigSimNode(context=ros.context, parameter_overrides=[Parameter("seed", value=5)]))
    ilc = ros.add(IlcNode(context=ros.context))          # defaults: method qnilc, the default variant
    ilc.rig.wait_for_rig(10.0)
    assert ilc.settings.config.method == "qnilc"
    result = run_campaign(ilc.rig, default_target().data, ilc.settings.config)
    assert result.converged, [r.rms_error_pct.round(2).tolist() for r in result.iterations]
    assert np.all(result.iterations[-1].rms_error_pct < 1.0)
    assert result.iterations[-1].iteration <= 5


@pytest.mark.slow
def test_force_blocks_stream_at_the_real_time_factor(ros):
    from ilc_drivefile.node import IlcNode
    from rig_msgs.msg import ForceBlock
    from rig_sim.node import RigSimNode

    rig_node = ros.add(RigSimNode(context=ros.context, parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("real_time_factor", value=4.0),
        Parameter("block_size", value=64)]))
    ilc = ros.add(IlcNode(context=ros.context))
    blocks = []
    ilc.create_subscription(ForceBlock, "rig/force_stream", blocks.append, 50)
    ilc.rig.wait_for_rig(10.0)
    drive = np.zeros((512, 3))                     # 2 s at 256 Hz -> 0.5 s at 4x real time
    drive[:, 0] = 100.0 * np.sin(np.linspace(0, 20 * np.pi, 512))
    import time
    t0 = time.monotonic()
    y = ilc.rig.play(drive, purpose="iteration", iteration=1)
    elapsed = time.monotonic() - t0
    assert 0.45 < elapsed < 5.0, elapsed
    deadline = time.monotonic() + 5
    while len(blocks) < 8 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert len(blocks) == 8
    assert [b.first_sample for b in blocks] == list(range(0, 512, 64))
    streamed = np.concatenate([np.asarray(b.channels[0].samples) for b in blocks])
    np.testing.assert_allclose(streamed, y[:, 0])
    assert blocks[0].channels[0].name == rig_node.model.response_channels[0]


@pytest.mark.slow
def test_run_iterate_publishes_target_and_reports_and_writes_the_run(ros, tmp_path):
    """The iterate job on one executor: ilc/target latched, one IterationReport per iteration
    carrying the played drive's id, and a summary that agrees with the reports."""
    import io
    import json

    from ilc_drivefile.iterate import EXIT_CONVERGED, run_iterate
    from ilc_drivefile.node import IlcNode
    from rig_msgs.msg import IterationReport, TimeHistory
    from rig_sim.node import RigSimNode
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    ros.add(RigSimNode(context=ros.context, parameter_overrides=[Parameter("rig", value="linear")]))
    ilc = ros.add(IlcNode(context=ros.context, parameter_overrides=[Parameter("report_every_iteration", value=False),
        Parameter("output_dir", value=str(tmp_path)), Parameter("identification_s", value=32.0),
        Parameter("save_iteration_drives", value=True)]))
    reports, targets = [], []
    ilc.create_subscription(IterationReport, "ilc/iteration_report", reports.append, 50)
    ilc.create_subscription(TimeHistory, "ilc/target", targets.append,
                            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
    out = io.StringIO()
    assert run_iterate(ilc, out) == EXIT_CONVERGED, out.getvalue()
    import time
    summary = json.loads((tmp_path / "latest" / "summary.json").read_text())
    deadline = time.monotonic() + 5
    while (len(reports) < len(summary["iterations"]) or not targets) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert [r.iteration for r in reports] == [it["k"] for it in summary["iterations"]]
    for r, it in zip(reports, summary["iterations"]):
        assert list(r.rms_error_pct) == pytest.approx(it["rms_error_pct"], abs=1e-5)
        assert r.drive_id.endswith("-initial" if r.iteration == 0 else "-iteration")
    assert reports[-1].converged and reports[-1].method == "qnilc"
    assert targets[0].kind == TimeHistory.KIND_TARGET and len(targets[0].channels) == 3
    assert (tmp_path / "latest" / "campaign.mcap").stat().st_size > 0
    from ilc_drivefile.core.files import read_time_history
    final = read_time_history(tmp_path / "latest" / "drive_final.drv")
    for it in summary["iterations"]:
        for ext in (".drv", ".csv"):
            assert (tmp_path / "latest" / f"drive_k{it['k']:02d}{ext}").is_file()
    last = read_time_history(tmp_path / "latest" / f"drive_k{summary['iterations'][-1]['k']:02d}.csv")
    np.testing.assert_allclose(final.data, last.data, rtol=1e-6, atol=1e-6 * np.abs(last.data).max())
    assert final.channel_names == ("drive_Fx", "drive_Fy", "drive_Z") and final.units == ("N", "N", "mm")


@pytest.mark.slow
def test_a_rig_returning_nan_mid_campaign_exits_3_and_keeps_the_iterations(ros, tmp_path):
    import io
    import json

    from ilc_drivefile.iterate import ExitCode, run_iterate
    from ilc_drivefile.node import IlcNode

    ilc = ros.add(IlcNode(context=ros.context, parameter_overrides=[Parameter("report_every_iteration", value=False),
        Parameter("output_dir", value=str(tmp_path)), Parameter("identification_s", value=32.0),
        Parameter("method", value="classical"), Parameter("tolerance_pct", value=1e-4),
        Parameter("target_band_filter", value=True)]))
    ilc.rig = ModelRig("linear", name="inprocess", nan_at=4)          # identification, k=0, k=1, then NaN at k=2
    out, err = io.StringIO(), io.StringIO()
    assert run_iterate(ilc, out, err=err) == ExitCode.RIG
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and "non-finite" in lines[0] and "2 completed iterations kept" in lines[0], lines
    run = tmp_path / "latest"
    summary = json.loads((run / "summary.json").read_text())
    assert [it["k"] for it in summary["iterations"]] == [0, 1]
    assert summary["failed"] and summary["failure"]["kind"] == "rig"
    assert (run / "drive_final.drv").is_file() and (run / "report.md").is_file()
    assert "Traceback" not in out.getvalue() + err.getvalue()


@pytest.mark.parametrize("params,code,word", [
    ([("identification_s", 1.0)], 2, "identification_s"),
    ([("nfft", 1000000), ("identification_s", 64.0)], 2, "identification_s"),
    ([("band_high_hz", 200.0)], 2, "band_high_hz"),
    ([("identification_level", 0.6)], 2, "identification_level"),
    ([], 3, "tripped"),
])
def test_what_only_the_rig_makes_impossible_is_refused_before_a_run_exists(ros, tmp_path, params, code, word):
    """Checks that need the rig (its sample rate, limits, state) still come before the run directory."""
    import io

    from ilc_drivefile.node import IlcNode
    from ilc_drivefile.iterate import run_iterate
    from rig_msgs.msg import RigStatus

    ilc = ros.add(IlcNode(context=ros.context, node_name=f"ilc_{word}_{len(params)}", parameter_overrides=[Parameter("report_every_iteration", value=False),
        Parameter("output_dir", value=str(tmp_path / "runs")), *[Parameter(k, value=v) for k, v in params]]))
    ilc.rig = ModelRig("linear", name="inprocess")
    if not params:
        ilc.rig.status = RigStatus(rig_name="inprocess", state=RigStatus.STATE_TRIPPED, channel="Fz_vert",
                                   reason="response limit 25000 N exceeded")
    out, err = io.StringIO(), io.StringIO()
    assert run_iterate(ilc, out, err=err) == code
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and word in lines[0] and "np." not in lines[0], lines
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow
def test_a_csv_target_without_time_column_needs_sample_rate(ros, tmp_path):
    """A CSV of channels only is refused without ``sample_rate:=`` (naming it) and used with it."""
    import io

    from ilc_drivefile.core.targets import default_target
    from ilc_drivefile.iterate import run_iterate
    from ilc_drivefile.node import IlcNode

    t = default_target()
    csv = tmp_path / "no_time.csv"
    lines = [",".join(f"{n} [{u}]" for n, u in zip(t.channel_names, t.units))]
    lines += [",".join(repr(float(v)) for v in row) for row in t.data[:2048]]
    csv.write_text("\n".join(lines) + "\n")
    for k, (params, code) in enumerate((([], 2), ([Parameter("sample_rate", value=256)], 0))):
        ilc = ros.add(IlcNode(context=ros.context, node_name=f"ilc_csv_{k}", parameter_overrides=[Parameter("report_every_iteration", value=False),
            Parameter("target_file", value=str(csv)), Parameter("output_dir", value=str(tmp_path / f"runs{k}")),
            Parameter("identification_s", value=32.0), Parameter("nfft", value=256), *params]))
        ilc.rig = ModelRig("linear", name="inprocess")
        out, err = io.StringIO(), io.StringIO()
        assert run_iterate(ilc, out, err=err) == code, err.getvalue()
        if code == 2:
            (line,) = err.getvalue().splitlines()
            assert "no_time.csv" in line and "sample_rate" in line
            assert not (tmp_path / f"runs{k}").exists()


@pytest.mark.slow
@pytest.mark.parametrize("live", [True, False])
def test_report_every_iteration_false_draws_the_report_once_at_the_end(ros, tmp_path, monkeypatch, live):
    """``report_every_iteration:=false``: the report worker draws nothing while the campaign runs;
    the report is still written, once, when it ends (true: the worker draws during the campaign)."""
    import io
    import threading

    from ilc_drivefile import outputs
    from ilc_drivefile.iterate import run_iterate
    from ilc_drivefile.node import IlcNode

    drawn: list[str] = []
    real = outputs.write_report_into

    def counting(*args, **kwargs):
        drawn.append(threading.current_thread().name)
        return real(*args, **kwargs)

    monkeypatch.setattr(outputs, "write_report_into", counting)
    ilc = ros.add(IlcNode(context=ros.context, node_name=f"ilc_live_{int(live)}", parameter_overrides=[
        Parameter("report_every_iteration", value=live), Parameter("output_dir", value=str(tmp_path / "runs")),
        Parameter("method", value="classical"), Parameter("gain", value=0.5), Parameter("max_iterations", value=3),
        Parameter("tolerance_pct", value=1e-3), Parameter("target_band_filter", value=True)]))
    ilc.rig = ModelRig("linear", name="inprocess")
    out, err = io.StringIO(), io.StringIO()
    assert run_iterate(ilc, out, err=err) in (0, 1), err.getvalue()
    run = next((tmp_path / "runs").iterdir())
    assert (run / "report.md").exists()
    during = [name for name in drawn if name == "report"]
    assert (len(during) > 0) if live else (during == [] and len(drawn) == 1), drawn
