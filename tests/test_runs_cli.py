"""``runs``: list the runs of an output directory, show one, export an iteration's drive from the
MCAP, recover a record cut short; every error one line and exit 2."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import road_like_target

pytest.importorskip("rig_msgs.msg")


def f32(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)


@pytest.fixture(scope="module")
def outdir(tmp_path_factory):
    """An output directory with a finished run and a run whose record was cut short (crash)."""
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from ilc_drivefile.record.writer import CampaignRecorder
    from ilc_drivefile.rundir import RunDirectory
    from ilc_drivefile.summary import summary_dict
    from rig_sim.core.published import benign_linear_rig

    root = tmp_path_factory.mktemp("runs")
    rig = benign_linear_rig()
    target = road_like_target(4.0)
    run_dir = RunDirectory.create(root)
    run = run_dir.path
    lg = CampaignRecorder(run / "campaign.mcap", campaign_id="feed", channel_names=rig.response_channels,
                          units=rig.response_units, drive_channels=rig.drive_channels, drive_units=rig.drive_units,
                          sample_rate=rig.sample_rate, target=target, parameters={"method": "classical"},
                          method="classical", tolerance_pct=1.0)
    cfg = CampaignConfig(method="classical", identification_s=16.0, nfft=256, max_iterations=2)
    result = run_campaign(rig, target, cfg, lg, keep_histories=True)
    lg.close(result)
    run_dir.write_json("summary.json", summary_dict(result, rig="linear", channel_names=rig.response_channels,
                                                    parameters={"method": "classical"}, target_source="test"))
    run_dir.release()                        # the run is over (iterate's end releases its lock)
    crashed = root / "20000101-000000"
    crashed.mkdir()
    data = (run / "campaign.mcap").read_bytes()
    (crashed / "campaign.mcap").write_bytes(data[:int(len(data) * 0.8)])
    return {"root": root, "run": run, "crashed": crashed, "result": result, "target": target, "rig": rig}


def _main(capsys, *argv):
    from ilc_drivefile.runs_cli import main
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_list_shows_finished_and_crashed_runs(outdir, capsys):
    for argv in (["list", str(outdir["root"])], ["list", "--dir", str(outdir["root"])]):
        code, out, _ = _main(capsys, *argv)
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
    code, out, _ = _main(capsys, "show", str(outdir["run"] / "campaign.mcap"), "--json")
    info = json.loads(out)
    assert [p["purpose"] for p in info["playouts_logged"]] == ["identification", "initial", "iteration", "iteration"]
    assert [it["k"] for it in info["iterations"]] == [0, 1, 2]


def test_show_of_a_crashed_run_reads_the_record(outdir, capsys):
    code, out, _ = _main(capsys, "show", outdir["crashed"].name, "--dir", str(outdir["root"]), "--json")
    assert code == 0
    info = json.loads(out)
    assert not info["summary"] and info["method"] == "classical"
    assert any("cut short" in e and "runs recover" in e for e in info["errors"])
    done = outdir["result"].iterations
    assert 1 <= len(info["iterations"]) < len(done)   # cut after k = 1
    for got, r in zip(info["iterations"], done):
        assert got["rms_error_pct"] == pytest.approx(list(r.rms_error_pct))


def test_export_any_iteration_drive(outdir, capsys, tmp_path):
    from ilc_drivefile.core.files import read_time_history
    res, rig, run = outdir["result"], outdir["rig"], outdir["run"]
    out_csv = tmp_path / "k1.csv"
    code, out, _ = _main(capsys, "export", str(run), "--iteration", "1", "-o", str(out_csv))
    assert code == 0 and "feed-0003-iteration" in out
    th = read_time_history(out_csv)
    assert th.channel_names == tuple(rig.drive_channels) and th.units == tuple(rig.drive_units)
    np.testing.assert_array_equal(th.data, f32(res.iterations[1].drive))   # as played, at the record's precision
    n = outdir["target"].shape[0]
    lead = (th.num_samples - n) // 2
    code, _, _ = _main(capsys, "export", str(run), "-k", "2", "--section")
    assert code == 0
    section = f32(res.iterations[2].drive[lead:lead + n])
    np.testing.assert_array_equal(read_time_history(run / "drive_k02.csv").data, section)
    np.testing.assert_array_equal(read_time_history(run / "drive_k02.drv").data, section)   # float32 exactly
    code, out, _ = _main(capsys, "export", str(run), "-k", "0", "--purpose", "identification", "-o",
                         str(tmp_path / "id.csv"))
    assert code == 0 and "identification" in out


def test_export_writes_a_drive_as_drv_with_time_type_drive_and_a_response_as_rsp(outdir, capsys, tmp_path):
    """No -o: a drive goes to drive_kNN_played.drv (TIME_TYPE DRIVE), a response to
    response_kNN_played.rsp (TIME_TYPE RESPONSE); -o names the file, not its TIME_TYPE."""
    from ilc_drivefile.core import rpc3
    from ilc_drivefile.core.files import read_time_history
    res, rig = outdir["result"], outdir["rig"]
    run = tmp_path / "run"
    shutil.copytree(outdir["run"], run)
    code, out, _ = _main(capsys, "export", str(run), "-k", "1")
    assert code == 0 and "TIME_TYPE DRIVE" in out, out
    assert not (run / "drive_k01_played.rsp").exists()
    assert rpc3.parse_header((run / "drive_k01_played.drv").read_bytes())["TIME_TYPE"] == "DRIVE"
    np.testing.assert_array_equal(read_time_history(run / "drive_k01_played.drv").data, f32(res.iterations[1].drive))
    code, out, _ = _main(capsys, "export", str(run), "-k", "1", "--response")
    assert code == 0
    rsp = run / "response_k01_played.rsp"
    assert rpc3.parse_header(rsp.read_bytes())["TIME_TYPE"] == "RESPONSE"
    th = read_time_history(rsp)
    assert th.channel_names == tuple(rig.response_channels)
    n = outdir["target"].shape[0]
    lead = (th.num_samples - n) // 2
    assert th.num_samples == res.iterations[1].drive.shape[0]
    np.testing.assert_array_equal(th.data[lead:lead + n], f32(res.iterations[1].response))   # the section kept
    code, _, _ = _main(capsys, "export", str(run), "-k", "1", "-o", str(tmp_path / "d.rsp"))
    assert code == 0 and rpc3.parse_header((tmp_path / "d.rsp").read_bytes())["TIME_TYPE"] == "DRIVE"
    code, _, _ = _main(capsys, "export", str(run), "-k", "1", "--time-type", "RESPONSE", "-o", str(tmp_path / "e.drv"))
    assert code == 0 and rpc3.parse_header((tmp_path / "e.drv").read_bytes())["TIME_TYPE"] == "RESPONSE"


def test_recover_through_the_cli(outdir, capsys, tmp_path):
    from mcap.reader import make_reader
    run = tmp_path / "crashed"
    shutil.copytree(outdir["crashed"], run)
    code, out, err = _main(capsys, "recover", str(run))
    assert code == 0 and err == "" and "last complete playout: " in out and "campaign.mcap.truncated" in out
    with open(run / "campaign.mcap", "rb") as fh:
        assert sum(1 for _ in make_reader(fh).iter_messages()) > 0
    code, out, _ = _main(capsys, "recover", str(run))
    assert code == 0 and "nothing to recover" in out
    code, _, _ = _main(capsys, "show", str(run), "--json")
    assert code == 0


def _one_line_error(code, out, err, *needles):
    assert code == 2 and out == "" and len(err.splitlines()) == 1 and err.startswith("runs: error: "), err
    for n in needles:
        assert n in err, err


def test_errors_are_one_line_and_exit_2(outdir, capsys, tmp_path, monkeypatch):
    _one_line_error(*_main(capsys, "export", str(outdir["run"]), "--iteration", "9"), "no accepted drive of iteration 9")
    _one_line_error(*_main(capsys, "show", "nope", "--dir", str(outdir["root"])), "nope", "no such run")
    _one_line_error(*_main(capsys, "export", str(outdir["crashed"]), "-k", "2", "-o", str(tmp_path / "x.csv")),
                    "cut short")
    _one_line_error(*_main(capsys, "export", str(outdir["run"])), "-k")                 # argparse, one line
    _one_line_error(*_main(capsys, "frobnicate"), "frobnicate")
    _one_line_error(*_main(capsys, "list", str(tmp_path / "missing")), "missing", "no such output directory")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "campaign.mcap").write_bytes(b"not an mcap at all")
    _one_line_error(*_main(capsys, "show", str(bad)), "campaign.mcap", "not an MCAP file")
    _one_line_error(*_main(capsys, "recover", str(bad)), "not an MCAP file")
    _one_line_error(*_main(capsys, "export", str(outdir["run"]), "-k", "1", "-o", str(tmp_path / "x.png")),
                    "x.png", "extension")
    # a directory that cannot be read
    real = Path.iterdir

    def denied(self):
        if self == tmp_path / "locked":
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    (tmp_path / "locked").mkdir()
    monkeypatch.setattr(Path, "iterdir", denied)
    _one_line_error(*_main(capsys, "list", str(tmp_path / "locked")), "locked", "Permission denied")


def test_export_to_an_unwritable_place_is_one_line(outdir, capsys, tmp_path):
    (tmp_path / "file").write_text("x")
    code, out, err = _main(capsys, "export", str(outdir["run"]), "-k", "1", "-o", str(tmp_path / "file" / "d.csv"))
    # 4 when the writer says OutputError; core.files says InputError for this today (exit 2)
    assert code in (2, 4) and out == "" and len(err.splitlines()) == 1 and "d.csv" in err
