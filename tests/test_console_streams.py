"""A closed stdout or stderr never fails a campaign or loses an output: the console goes silent,
the campaign and its files go on (``iterate | head -1``, ``runs show latest | head -2``)."""
from __future__ import annotations

import io
import json
import subprocess
import sys

import pytest

from ilc_drivefile.streams import ConsoleStream, console, reopen_closed_fds


class ClosingPipe(io.StringIO):
    """A console whose reader goes away after ``lines`` lines (what ``head -n`` does)."""

    def __init__(self, lines: int) -> None:
        super().__init__()
        self.left = lines

    def write(self, text: str) -> int:
        if self.left <= 0:
            raise BrokenPipeError(32, "Broken pipe")
        self.left -= text.count("\n")
        return super().write(text)

    def flush(self) -> None:
        if self.left < 0:
            raise BrokenPipeError(32, "Broken pipe")


def test_a_console_stream_goes_silent_when_its_pipe_closes():
    pipe = ClosingPipe(1)
    out = console(pipe)
    print("first", file=out, flush=True)
    print("second", file=out, flush=True)       # raises inside: swallowed
    print("third", file=out, flush=True)
    assert pipe.getvalue() == "first\n" and out.lost == "Broken pipe"
    assert console(out) is out and not out.isatty()
    silent = ConsoleStream(None)
    print("nowhere", file=silent, flush=True)
    assert silent.lost


@pytest.mark.slow
@pytest.mark.parametrize("closed", ["stdout", "stderr", "both"])
def test_a_closed_console_does_not_fail_a_converged_campaign(tmp_path, closed):
    """run_iterate with its console pipes closed after one line: exit 0, summary converged, every file."""
    import rclpy
    from rclpy.parameter import Parameter

    from conftest import next_domain_id
    from ilc_drivefile.iterate import ExitCode, run_iterate
    from ilc_drivefile.node import IlcNode
    from helpers.inprocess import ModelRig

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=next_domain_id())
    node = None
    out = ClosingPipe(1) if closed in ("stdout", "both") else io.StringIO()
    err = ClosingPipe(0) if closed in ("stderr", "both") else io.StringIO()
    try:
        node = IlcNode(context=context, parameter_overrides=[
            Parameter("output_dir", value=str(tmp_path)), Parameter("identification_s", value=32.0)])
        node.rig = ModelRig("linear", name="inprocess")
        code = run_iterate(node, out, err=err)
    finally:
        if node is not None:
            node.destroy_node()
        context.try_shutdown()
    assert code == ExitCode.CONVERGED, (out.getvalue(), err.getvalue())
    summary = json.loads((tmp_path / "latest" / "summary.json").read_text())
    assert summary["converged"] and summary["failure"] is None, summary["stop_reason"]
    for name in ("drive_final.drv", "drive_final.csv", "campaign.mcap", "report.md", "checkpoint.npz"):
        assert (tmp_path / "latest" / name).is_file(), name
    if closed != "stderr":
        assert out.getvalue().count("\n") == 1


def test_runs_show_into_a_pipe_closed_after_two_lines_exits_0(tmp_path):
    """``runs show RUN | head -2``: exit 0 and nothing on stderr (was 'runs: error: : Broken pipe', 2)."""
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from ilc_drivefile.record.writer import CampaignRecorder
    from ilc_drivefile.rundir import RunDirectory
    from ilc_drivefile.summary import summary_dict
    from rig_sim.core.published import benign_linear_rig
    from conftest import road_like_target

    rig, target = benign_linear_rig(), road_like_target(4.0)
    run = RunDirectory.create(tmp_path)
    rec = CampaignRecorder(run.path / "campaign.mcap", campaign_id="pipe", channel_names=rig.response_channels,
                           units=rig.response_units, drive_channels=rig.drive_channels, drive_units=rig.drive_units,
                           sample_rate=rig.sample_rate, target=target, parameters={"method": "classical"})
    result = run_campaign(rig, target, CampaignConfig(method="classical", identification_s=16.0, nfft=256,
                                                      max_iterations=2), rec)
    rec.close(result)
    run.write_json("summary.json", summary_dict(result, rig="linear", channel_names=rig.response_channels,
                                               parameters={"method": "classical"}, target_source="test"))
    code = ("import sys; sys.argv = ['runs', 'show', sys.argv[1]]; from ilc_drivefile.runs_cli import main; "
            "raise SystemExit(main())")
    proc = subprocess.Popen([sys.executable, "-c", code, str(run.path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, bufsize=1)
    assert proc.stdout is not None and proc.stderr is not None
    head = [proc.stdout.readline() for _ in range(2)]
    proc.stdout.close()                               # what head -2 does
    rc = proc.wait(timeout=60)
    err = proc.stderr.read()
    assert head[0].startswith("run ") and rc == 0 and err == "", (rc, err)


def test_reopen_closed_fds_puts_dev_null_on_a_closed_descriptor():
    code = ("import os, sys; os.close(1); from ilc_drivefile.streams import reopen_closed_fds; "
            "opened = reopen_closed_fds(); f = open(os.devnull + '', 'rb'); "
            "sys.stderr.write(f'{opened} {f.fileno()}')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stderr.split()[0] == "[1]" and int(out.stderr.split()[1]) > 2, out.stderr
