"""Campaigns that outlive a shift: stop cleanly on SIGINT/SIGTERM, start from a drive or a reused
identification, drive files a controller plays."""
from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import Rig, env as _env, executable, next_domain_id
from helpers.processes import Iterate, iterate

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_stops_within_2_s_and_writes_the_outputs(tmp_path: Path, sig, code):
    domain = next_domain_id()
    rig = Rig(domain, "rig:=linear", "real_time_factor:=4.0")
    try:
        it = Iterate(domain, "identification_s:=16.0", "nfft:=256", f"output_dir:={tmp_path}",
                     "method:=classical", "tolerance_pct:=0.0001", "target_band_filter:=true", debug=True)
        it.wait_for("k=  1")
        # playouts: identification, initial, k = 1, k = 2: the fourth drive is the second iteration's
        deadline = time.monotonic() + 60
        while not any("-0004-iteration sent" in ln for ln in it.err) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert any("-0004-iteration sent" in ln for ln in it.err), "".join(it.out + it.err)
        time.sleep(0.5)                          # it is being played now (about 5 s at real_time_factor 4)
        it.proc.send_signal(sig)
        sent = time.monotonic()
        assert it.finish() == code, "".join(it.out + it.err)
        elapsed = time.monotonic() - sent
    finally:
        rig.stop()
    text = "".join(it.out + it.err)
    assert "Traceback" not in text, text
    assert elapsed < 2.0 + 0.5, elapsed         # (0.5 s: interpreter exit)
    run = tmp_path / "latest"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["failure"]["kind"] == "stopped" and signal.Signals(sig).name in summary["stop_reason"]
    assert "aborted on the rig" in summary["stop_reason"]        # the rig answered RESULT_ABORTED
    assert [i["k"] for i in summary["iterations"]] == [0, 1]
    assert (run / "drive_final.drv").is_file() and (run / "report.md").is_file()
    assert (run / "checkpoint.npz").is_file()
    errors = [ln for ln in it.err if ln.startswith("iterate: error:")]
    assert len(errors) == 1 and "resume:=" in errors[0]


def test_start_from_an_earlier_drive_and_from_a_reused_identification(tmp_path: Path):
    from ilc_drivefile.core.files import read_time_history
    domain = next_domain_id()
    rig = Rig(domain, "rig:=linear")
    try:
        first = iterate(domain, tmp_path / "first", "max_iterations:=3")
        assert first.returncode == 0, first.stdout + first.stderr
        run1 = (tmp_path / "first" / "latest").resolve()
        drive = run1 / "drive_final.drv"
        second = iterate(domain, tmp_path / "second", f"initial_drive_file:={drive}", f"frf_from:={run1}")
        assert second.returncode == 0, second.stdout + second.stderr
    finally:
        rig.stop()
    s1 = json.loads((run1 / "summary.json").read_text())
    s2 = json.loads((tmp_path / "second" / "latest" / "summary.json").read_text())
    assert s2["playouts"]["identification"] == 0                  # the FRF was reused
    assert s2["iterations"][0]["rms_error_pct"] == pytest.approx(s1["iterations"][-1]["rms_error_pct"], abs=0.2)
    assert s2["converged_at_iteration"] == 0                      # it starts where the first ended
    played = read_time_history(tmp_path / "second" / "latest" / "drive_final.drv").data
    np.testing.assert_allclose(played, read_time_history(drive).data, rtol=1e-6, atol=1e-3)


def test_bad_starting_points_are_refused_in_one_line(tmp_path: Path):
    from ilc_drivefile.core.files import write_time_history
    from ilc_drivefile.core.records import TimeHistory
    domain = next_domain_id()
    rig = Rig(domain, "rig:=linear")
    wrong = tmp_path / "wrong.csv"
    write_time_history(wrong, TimeHistory(np.zeros((100, 2)), 256.0, ("a", "b"), ("N", "N")))
    try:
        for params, word in ((f"initial_drive_file:={wrong}", "wrong.csv"), (f"frf_from:={tmp_path}", "frf.npz"),
                             (f"resume:={tmp_path}", "resume")):
            out = iterate(domain, tmp_path / "runs", params)
            assert out.returncode == 2, out.stdout + out.stderr
            errors = [ln for ln in out.stderr.splitlines() if ln.startswith("iterate: error:")]
            assert len(errors) == 1 and word in errors[0], out.stderr
            assert not (tmp_path / "runs").exists()
    finally:
        rig.stop()


def _csv(path: Path) -> np.ndarray:
    from ilc_drivefile.core.files import read_time_history
    return read_time_history(path).data


def test_kill_9_then_resume_equals_an_uninterrupted_campaign(tmp_path: Path):
    """On a deterministic rig (no transducer noise) a campaign killed mid-playout and resumed in
    its run directory ends with the same iterations and final drive as one never killed; only
    the playout in flight is played again, the identification once; the record stays one."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    domain = next_domain_id()
    params = ("identification_s:=32.0",)
    rig = Rig(domain, "noise_pct:=0.0", "real_time_factor:=8.0")
    try:
        rig.wait_ready()
        whole = iterate(domain, tmp_path / "whole", *params)
        assert whole.returncode == 0, whole.stdout + whole.stderr
        it = Iterate(domain, *params, f"output_dir:={tmp_path / 'cut'}")
        it.wait_for("k=  2")
        time.sleep(1.0)                                  # inside iteration 3's playout
        it.proc.kill()
        it.finish()
        run = (tmp_path / "cut" / "latest").resolve()
        assert not (run / "summary.json").exists()
        resumed = iterate(domain, tmp_path / "cut", "resume:=latest")
        assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    finally:
        rig.stop()
    a = json.loads((tmp_path / "whole" / "latest" / "summary.json").read_text())
    b = json.loads((run / "summary.json").read_text())
    assert [i["k"] for i in b["iterations"]] == [i["k"] for i in a["iterations"]]
    for x, y in zip(a["iterations"], b["iterations"]):
        assert x["rms_error_pct"] == pytest.approx(y["rms_error_pct"], abs=1e-6)
    assert b["playouts"] == a["playouts"] and b["playouts"]["identification"] == 1
    fa, fb = _csv(tmp_path / "whole" / "latest" / "drive_final.csv"), _csv(run / "drive_final.csv")
    np.testing.assert_allclose(fb, fa, rtol=0, atol=1e-6 * np.abs(fa).max())
    resumed_lines = [ln for ln in resumed.stdout.splitlines() if ln.startswith("k=")]
    assert resumed_lines and not resumed_lines[0].startswith("k=  0")   # nothing completed is played again
    with open(run / "campaign.mcap", "rb") as fh:                      # one record, standard readers open it
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        reports = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/campaign/iteration_report"])]
    # every iteration is in the record (the checkpoint is written only once the record holds the
    # playout); a playout recorded in the instant between the two may be there twice
    assert sorted({r.iteration for r in reports}) == [i["k"] for i in b["iterations"]]
