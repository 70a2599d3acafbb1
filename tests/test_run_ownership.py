"""A run directory nothing can corrupt, through the executables over DDS: one process owns it
(a second resume is refused naming the holder), a checkpoint that loads but is wrong changes
nothing, no output follows a symbolic link, and ``latest`` is handled whatever is in its place."""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import Rig, env as _env, executable, next_domain_id, road_like_target
from helpers.processes import Iterate

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)

#: a short campaign: 4 s target (6 s played), classical ILC that never reaches its tolerance
CAMPAIGN = ("identification_s:=8.0", "nfft:=256", "method:=classical", "tolerance_pct:=0.0001",
            "max_iterations:=4", "rig_timeout_s:=20.0", "target_band_filter:=true")   # below the CSV's floor


def run_iterate(domain: int, *params: str, timeout: float = 180) -> subprocess.CompletedProcess:
    cmd = [executable("ilc_drivefile", "iterate"), "--ros-args", *[a for p in params for a in ("-p", p)]]
    return subprocess.run(cmd, env=_env(domain), capture_output=True, text=True, timeout=timeout)


def error_lines(text: str) -> list[str]:
    assert "Traceback" not in text, text
    return [ln for ln in text.splitlines() if ln.startswith("iterate: error:")]


def snapshot(run: Path) -> dict[str, bytes]:
    """Every file of a run directory but its lock, with its bytes."""
    return {p.name: p.read_bytes() for p in sorted(run.iterdir()) if p.is_file() and p.name != ".lock"}


def write_target(path: Path) -> Path:
    from ilc_drivefile.core.files import write_time_history
    from ilc_drivefile.core.records import TimeHistory
    write_time_history(path, TimeHistory(road_like_target(4.0), 256.0, ("Fx_long", "Fy_lat", "Fz_vert"),
                                         ("N", "N", "N")))
    return path


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """Two rigs named alike in two namespaces (the same model), and a campaign on /rig_a stopped by
    SIGTERM in its second iteration: a run directory to resume."""
    root = tmp_path_factory.mktemp("lab")
    domain = next_domain_id()
    target = write_target(root / "target.csv")
    rigs = [Rig(domain, "rig:=linear", "rig_name:=corner", "real_time_factor:=4.0", "noise_pct:=0.0", ns=ns)
            for ns in ("/rig_a", "/rig_b")]
    try:
        for r in rigs:
            r.wait_ready()
        it = Iterate(domain, *CAMPAIGN, f"target_file:={target}", f"output_dir:={root / 'runs'}",
                     "rig_namespace:=/rig_a")
        it.wait_for("k=  1")
        time.sleep(0.5)                                   # in the second iteration's playout
        it.proc.send_signal(signal.SIGTERM)
        assert it.finish() == 143, "".join(it.out + it.err)
        run = (root / "runs" / "latest").resolve()
        assert (run / "summary.json").is_file() and (run / "checkpoint.npz").is_file()
        yield {"domain": domain, "root": root, "run": run, "target": target, "rigs": rigs}
    finally:
        for r in rigs:
            r.stop()


def copy_run(lab, name: str) -> Path:
    out = lab["root"] / name
    out.mkdir()
    run = out / lab["run"].name
    shutil.copytree(lab["run"], run, symlinks=True)
    return run


def test_two_concurrent_resumes_one_refused_naming_the_holder_and_the_record_is_whole(lab):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    run = copy_run(lab, "two")
    domain = lab["domain"]
    first = Iterate(domain, f"resume:={run}", "rig_namespace:=/rig_a", "rig_timeout_s:=20.0")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (run / ".lock").read_text().startswith(f"{first.proc.pid} "):
        assert first.proc.poll() is None, "".join(first.out + first.err)
        time.sleep(0.05)                                  # the first owns the directory now
    second = run_iterate(domain, f"resume:={run}", "rig_namespace:=/rig_b", "rig_timeout_s:=20.0")
    listed = subprocess.run([executable("ilc_drivefile", "runs"), "list", str(run.parent)], capture_output=True,
                            text=True, timeout=60)
    assert first.proc.poll() is None, "the first resume ended before the second was refused"
    row = next(ln for ln in listed.stdout.splitlines() if ln.startswith(run.name))
    assert " running " in f" {row} ", listed.stdout              # its old summary.json is not believed
    code = first.finish()
    assert code == 1, "".join(first.out + first.err)      # the iteration limit (tolerance unreachable)
    (line,) = error_lines(second.stdout + second.stderr)
    assert second.returncode == 2, second.stderr
    assert "resume" in line and f"pid {first.proc.pid} on host {socket.gethostname()}" in line, line
    summary = json.loads((run / "summary.json").read_text())
    assert [i["k"] for i in summary["iterations"]] == [0, 1, 2, 3, 4]
    assert summary["rig"] == "corner"
    with open(run / "campaign.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        reports = [m.iteration for _, _, _, m in reader.iter_decoded_messages(topics=["/campaign/iteration_report"])]
        drives = [m.id for _, _, _, m in reader.iter_decoded_messages(topics=["/campaign/drive"])]
        events = [json.loads(m.data) for _, _, _, m in reader.iter_decoded_messages(topics=["/campaign/events"])]
    assert sorted(reports) == [0, 1, 2, 3, 4]            # no playout recorded twice
    assert len(drives) == len(set(drives))
    played = [(e["purpose"], e["iteration"]) for e in events if e.get("event") == "playout"]
    assert sorted(played) == sorted({("identification", -1), ("initial", 0)} | {("iteration", k) for k in range(1, 5)})


def _edit_checkpoint(path: Path, arrays=None, meta=None) -> None:
    with np.load(path, allow_pickle=False) as npz:
        data = {k: npz[k] for k in npz.files}
    m = json.loads(data["meta.json"].tobytes().decode("utf-8"))
    if meta is not None:
        meta(m)
    data.update(arrays or {})
    data["meta.json"] = np.frombuffer(json.dumps(m).encode("utf-8"), dtype=np.uint8)
    with open(path, "wb") as fh:
        np.savez(fh, **data)


@pytest.mark.parametrize("what,arrays,meta,needle", [
    ("drive of the wrong shape", {"drive": np.zeros((100, 3))}, None, "checkpoint: drive: shape (100, 3)"),
    ("a metadata field of the wrong type", None, lambda m: m["extra"]["rig"].update(sample_rate="256"),
     "extra.rig.sample_rate"),
    ("a history entry of the wrong type", None, lambda m: m["history"][0].update(k="zero"), "history[0].k"),
])
def test_a_loadable_but_wrong_checkpoint_exits_2_and_changes_nothing(lab, what, arrays, meta, needle):
    run = copy_run(lab, what.replace(" ", "_"))
    _edit_checkpoint(run / "checkpoint.npz", arrays, meta)
    before = snapshot(run)
    out = run_iterate(lab["domain"], f"resume:={run}", "rig_namespace:=/rig_a")
    (line,) = error_lines(out.stdout + out.stderr)
    assert out.returncode == 2 and needle in line and "checkpoint.npz" in line, out.stderr
    assert snapshot(run) == before                       # summary.json byte-identical, record unchanged


def test_a_symlinked_record_is_never_written_through(lab):
    run = copy_run(lab, "symlinked")
    outside = lab["root"] / "elsewhere.mcap"
    shutil.move(run / "campaign.mcap", outside)
    os.symlink(outside, run / "campaign.mcap")
    before, size = outside.read_bytes(), outside.stat().st_size
    listing = snapshot(run)
    out = run_iterate(lab["domain"], f"resume:={run}", "rig_namespace:=/rig_a")
    (line,) = error_lines(out.stdout + out.stderr)
    assert out.returncode == 2 and "campaign.mcap" in line and "symbolic link" in line, out.stderr
    assert outside.read_bytes() == before and outside.stat().st_size == size
    assert snapshot(run) == listing and (run / "campaign.mcap").is_symlink()


@pytest.mark.parametrize("kind", ["directory", "file"])
def test_latest_taken_by_a_file_or_a_directory_is_refused_naming_it(lab, tmp_path, kind):
    out_dir = tmp_path / "runs"
    out_dir.mkdir()
    latest = out_dir / "latest"
    if kind == "directory":
        latest.mkdir()
        (latest / "mine.txt").write_text("keep me")
    else:
        latest.write_text("keep me")
    out = run_iterate(lab["domain"], *CAMPAIGN, f"target_file:={lab['target']}", f"output_dir:={out_dir}",
                      "rig_namespace:=/rig_b")
    (line,) = error_lines(out.stdout + out.stderr)
    assert out.returncode == 4 and str(latest) in line and kind in line, out.stderr
    assert sorted(p.name for p in out_dir.iterdir()) == ["latest"]   # no run directory, no stray link
    assert (latest / "mine.txt" if kind == "directory" else latest).read_text() == "keep me"


def test_a_dangling_latest_is_replaced_and_a_failed_create_leaves_no_debris(tmp_path, monkeypatch):
    from ilc_drivefile.core.atomic import OutputError
    from ilc_drivefile.rundir import RunDirectory
    latest = tmp_path / "latest"
    latest.symlink_to("20000101-000000")
    run = RunDirectory.create(tmp_path)
    run.release()
    assert latest.resolve() == run.path.resolve() and (run.path / ".lock").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["latest", run.path.name])

    def refuse(src, dst):
        raise PermissionError(13, "Permission denied", str(dst))

    monkeypatch.setattr(os, "replace", refuse)                       # pointing latest fails
    with pytest.raises(OutputError):
        RunDirectory.create(tmp_path / "other")
    assert sorted(p.name for p in (tmp_path / "other").iterdir()) == []   # no run directory, no .latest-NNNN


def test_a_resume_on_another_rig_is_refused_unless_told_to_continue_on_it(tmp_path):
    """A campaign on rig suspension resumed on rig bump-stop (the same channel names): refused in one
    line; with continue_on_rig:=true it goes on in a new run directory, identified again on the new
    rig and starting from the last accepted drive."""
    from ilc_drivefile.core.files import read_time_history
    from ilc_drivefile.runs_cli import find_drive
    domain = next_domain_id()
    # in a namespace, named by their models: iterate is told where the rig is (no discovery grace)
    params = ("identification_s:=16.0", "nfft:=256", "max_iterations:=1", "tolerance_pct:=0.0001",
              "target_band_filter:=true", f"output_dir:={tmp_path / 'runs'}", "rig_timeout_s:=20.0", "rig_namespace:=/lab")
    rig = Rig(domain, "rig:=suspension", "rig_name:=suspension", ns="/lab")
    try:
        first = run_iterate(domain, *params)
    finally:
        rig.stop()
    assert first.returncode == 1, first.stdout + first.stderr
    old = (tmp_path / "runs" / "latest").resolve()
    before = snapshot(old)
    rig = Rig(domain, "rig:=bump-stop", "rig_name:=bump-stop", ns="/lab")
    try:
        refused = run_iterate(domain, f"resume:={old}", "rig_timeout_s:=20.0", "rig_namespace:=/lab")
        cont = run_iterate(domain, f"resume:={old}", "continue_on_rig:=true", "rig_timeout_s:=20.0",
                           "rig_namespace:=/lab")
    finally:
        rig.stop()
    (line,) = error_lines(refused.stdout + refused.stderr)
    assert refused.returncode == 2 and "another rig" in line and "'suspension'" in line and "'bump-stop'" in line
    assert "continue_on_rig:=true" in line
    assert cont.returncode == 1, cont.stdout + cont.stderr
    assert snapshot(old) == before                                 # the old run is left as it was
    new = (tmp_path / "runs" / "latest").resolve()
    assert new != old
    summary = json.loads((new / "summary.json").read_text())
    assert summary["rig"] == "bump-stop" and summary["playouts"]["identification"] == 1   # identified again
    msg, _, _ = find_drive(new / "campaign.mcap", 0, "initial")
    last = read_time_history(old / "drive_final.csv").data
    np.testing.assert_allclose(msg.data, last, rtol=1e-5, atol=1e-6 * np.abs(last).max())
