"""``runs``: list the runs of an output directory, show one, export an iteration's drive from the MCAP."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import road_like_target

pytest.importorskip("rig_msgs.msg")


@pytest.fixture(scope="module")
def outdir(tmp_path_factory):
    """An output directory with a finished run and a run whose record was cut short (crash)."""
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from ilc_drivefile.mcap_log import McapCampaignLogger
    from ilc_drivefile.rundir import RunDirectory
    from ilc_drivefile.summary import summary_dict
    from rig_sim.core.published import benign_linear_rig

    root = tmp_path_factory.mktemp("runs")
    rig = benign_linear_rig()
    target = road_like_target(4.0)
    run_dir = RunDirectory.create(root)
    run = run_dir.path
    lg = McapCampaignLogger(run / "campaign.mcap", campaign_id="feed", channel_names=rig.response_channels,
                            units=rig.response_units, drive_channels=rig.drive_channels,
                            drive_units=rig.drive_units, sample_rate=rig.sample_rate, target=target,
                            parameters={"method": "classical"}, method="classical", tolerance_pct=1.0)
    cfg = CampaignConfig(method="classical", identification_s=16.0, nfft=256, max_iterations=2)
    result = run_campaign(rig, target, cfg, lg, keep_histories=True)
    lg.close(result)
    run_dir.write_json("summary.json", summary_dict(result, rig="linear", channel_names=rig.response_channels,
                                                         parameters={"method": "classical"}, target_source="test"))
    crashed = root / "20000101-000000"
    crashed.mkdir()
    data = (run / "campaign.mcap").read_bytes()
    (crashed / "campaign.mcap").write_bytes(data[:int(len(data) * 0.6)])
    return {"root": root, "run": run, "crashed": crashed, "result": result, "target": target, "rig": rig}


def _main(capsys, *argv):
    from ilc_drivefile.runs_cli import main
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_list_shows_finished_and_crashed_runs(outdir, capsys):
    code, out, _ = _main(capsys, "list", "--dir", str(outdir["root"]))
    assert code == 0
    lines = {ln.split()[0]: ln for ln in out.splitlines()[1:]}
    assert set(lines) == {outdir["run"].name, outdir["crashed"].name}     # not the 'latest' link twice
    fin = lines[outdir["run"].name]
    assert "not converged" in fin and "classical" in fin
    assert f"{outdir['result'].iterations[-1].max_rms_error_pct:.3f}" in fin
    assert "incomplete" in lines[outdir["crashed"].name]


def test_show_lists_iterations_playouts_errors_and_files(outdir, capsys):
    code, out, _ = _main(capsys, "show", "latest", "--dir", str(outdir["root"]))
    assert code == 0
    for r in outdir["result"].iterations:
        assert f"{r.rms_error_pct[0]:.3f}" in out
    assert "campaign.mcap" in out and "summary.json" in out and "errors: none" in out
    code, out, _ = _main(capsys, "show", str(outdir["run"]), "--json")
    info = json.loads(out)
    assert [p["purpose"] for p in info["playouts_logged"]] == ["identification", "initial", "iteration", "iteration"]
    assert [it["k"] for it in info["iterations"]] == [0, 1, 2]


def test_show_of_a_crashed_run_reads_the_record(outdir, capsys):
    code, out, _ = _main(capsys, "show", outdir["crashed"].name, "--dir", str(outdir["root"]), "--json")
    assert code == 0
    info = json.loads(out)
    assert not info["summary"] and info["method"] == "classical"
    assert any("cut short" in e for e in info["errors"])
    done = outdir["result"].iterations
    assert 1 <= len(info["iterations"]) < len(done) + 1
    for got, r in zip(info["iterations"], done):
        assert got["rms_error_pct"] == pytest.approx(list(r.rms_error_pct))


def test_export_any_iteration_drive(outdir, capsys, tmp_path):
    from ilc_drivefile.core.files import read_time_history
    res, rig, run = outdir["result"], outdir["rig"], outdir["run"]
    # full played record (lead-in/out) to .csv: exact; it is the drive the rig played
    out_csv = tmp_path / "k1.csv"
    code, out, _ = _main(capsys, "export", str(run), "--iteration", "1", "-o", str(out_csv))
    assert code == 0 and "feed-0003-iteration" in out
    th = read_time_history(out_csv)
    assert th.channel_names == tuple(rig.drive_channels) and th.units == tuple(rig.drive_units)
    np.testing.assert_array_equal(th.data, res.iterations[1].drive)   # as played, like drive_final
    n = outdir["target"].shape[0]
    lead = (th.num_samples - n) // 2
    # target section only, both formats into the run directory
    code, _, _ = _main(capsys, "export", str(run), "-k", "2", "--section")
    assert code == 0
    section = res.iterations[2].drive[lead:lead + n]
    np.testing.assert_array_equal(read_time_history(run / "drive_k02.csv").data, section)
    rsp = read_time_history(run / "drive_k02.rsp").data
    np.testing.assert_allclose(rsp, section, rtol=1e-6, atol=1e-6 * np.abs(rsp).max())
    np.testing.assert_array_equal(res.final_drive, res.iterations[2].drive)   # the last accepted, as played


def test_export_errors(outdir, capsys, tmp_path):
    code, _, err = _main(capsys, "export", str(outdir["run"]), "--iteration", "9")
    assert code == 2 and "no accepted drive of iteration 9" in err
    code, _, err = _main(capsys, "show", "nope", "--dir", str(outdir["root"]))
    assert code == 2 and "no such run" in err
    code, _, err = _main(capsys, "export", str(outdir["crashed"]), "-k", "2", "-o", str(tmp_path / "x.csv"))
    assert code == 2 and "cut short" in err
