"""Drive sets: the schedule (YAML, CSV, a list), the shipped example set on the default rig's model
(one identification, every target converged, a folder per target, the set's summary, the target's
name on every message of its record, runs list/show), and a set that failed in its second target
resumed to the same drives as an uninterrupted one."""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ilc_drivefile.core.driveset import SET_FILE, read_schedule, set_summary, target_row
from ilc_drivefile.core.records import InputError
from helpers.inprocess import ModelRig


# -- the schedule --------------------------------------------------------------------------------
def test_a_yaml_schedule_names_files_tolerances_bands_and_an_order(tmp_path):
    (tmp_path / "s.yaml").write_text(
        "targets:\n"
        "  - {name: b, file: two.rsp, order: 2, tolerance_pct: 2.0, target_band_filter: true}\n"
        "  - {file: sub/one.csv, order: 1, damage_ratio_band: [0.8, 1.25], sample_rate: 512}\n")
    ds = read_schedule(str(tmp_path / "s.yaml"))
    assert [t.name for t in ds.targets] == ["one", "b"]                  # by order
    one, b = ds.targets
    assert one.file == str(tmp_path / "sub" / "one.csv") and one.overrides == {"damage_ratio_band": [0.8, 1.25],
                                                                              "sample_rate": 512.0}
    assert b.overrides == {"tolerance_pct": 2.0, "target_band_filter": True} and b.folder(2) == "02_b"


def test_a_csv_schedule_and_a_list_of_files(tmp_path):
    (tmp_path / "s.csv").write_text("# a schedule\nname,file,peak_ratio_band,tolerance_pct\n"
                                    "x,x.rsp,0.9 1.1,\ny,y.rsp,,1.5\n")
    ds = read_schedule(str(tmp_path / "s.csv"))
    assert [(t.name, t.overrides) for t in ds.targets] == [("x", {"peak_ratio_band": [0.9, 1.1]}),
                                                           ("y", {"tolerance_pct": 1.5})]
    ds = read_schedule("a.rsp, dir/b.csv")
    assert [(t.name, t.file) for t in ds.targets] == [("a", "a.rsp"), ("b", "dir/b.csv")]


@pytest.mark.parametrize("text,field", [
    ("targets: []\n", "targets"),
    ("targets:\n  - {name: a}\n", "target 1: file"),
    ("targets:\n  - {file: a.rsp, gain: 2}\n", "target 1: gain"),
    ("targets:\n  - {file: a.rsp}\n  - {file: b/a.rsp}\n", "name a"),
    ("targets:\n  - {file: a.rsp, order: 1}\n  - {file: b.rsp}\n", "order"),
    ("targets:\n  - {file: a.rsp, tolerance_pct: much}\n", "target 1: tolerance_pct"),
    ("targets:\n  - {file: a.rsp, target_band_filter: maybe}\n", "target 1: target_band_filter"),
    ("targets:\n  - {file: a.rsp, name: 'x y'}\n", "target 1: name"),
    ("targets: [\n", "line"),
    ("rigs: []\n", "targets"),
])
def test_a_bad_schedule_is_refused_in_one_line_naming_the_target_and_key(tmp_path, text, field):
    (tmp_path / "s.yaml").write_text(text)
    with pytest.raises(InputError) as exc:
        read_schedule(str(tmp_path / "s.yaml"))
    assert exc.value.field.startswith(field) and "\n" not in str(exc.value)


def test_the_shipped_example_schedule_names_three_files_that_exist():
    ds = read_schedule("example")
    assert [t.name for t in ds.targets] == ["rough_road", "pothole", "brake_corner"]
    assert all(Path(t.file).is_file() for t in ds.targets)


@pytest.mark.slow
def test_the_example_sets_files_are_rebuilt_byte_for_byte():
    import subprocess
    import sys
    from conftest import REPO
    out = subprocess.run([sys.executable, str(REPO / "scripts" / "make_example_set"), "--check"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.count("matches a fresh build") == 3


def test_the_set_summary_totals_its_targets():
    ds = read_schedule("a.rsp,b.rsp")
    s1 = {"converged": True, "converged_at_iteration": 3, "playouts": {"identification": 1, "total": 4},
          "iterations": [{"k": 3, "rms_error_pct": [0.5, 0.9]}], "channel_names": ["x", "y"],
          "signoff": {"held": {"held": True}}, "failure": None, "stop_reason": "converged"}
    rows = [target_row(ds.targets[0], 1, s1, record_s=10.0, identification_s=64.0),
            target_row(ds.targets[1], 2, None, record_s=10.0, identification_s=64.0)]
    assert rows[0]["worst_channel"] == "y" and rows[0]["rig_time_s"] == 4 * 10.0 + 64.0
    s = set_summary(rows, schedule="x", rig="r", parameters={})
    assert s["totals"] == {"targets": 2, "converged": 1, "playouts": 4, "identification": 1, "rig_time_s": 104.0,
                           "playouts_with_identification": 5}
    assert not s["converged"] and s["stop_reason"] == "1 of 2 targets converged"


# -- the example set through iterate, on the default rig's model -----------------------------------
class FailingRig(ModelRig):
    """The default rig's model whose ``fail_at``-th playout returns NaN (a transducer gone bad)."""

    def __init__(self, fail_at: int) -> None:
        super().__init__(noise_pct=0.0)
        self.fail_at = fail_at

    def play(self, drive, purpose="", iteration=-1):
        y = super().play(drive, purpose, iteration)
        if len(self.played) == self.fail_at:
            y[len(y) // 2, 1] = np.nan
        return y


def _run_set(ros, out_dir: Path, rig, name: str, **params):
    from ilc_drivefile.iterate import run_iterate
    from ilc_drivefile.node import IlcNode
    ilc = ros.add(IlcNode(context=ros.context, node_name=name, parameter_overrides=[Parameter("report_every_iteration", value=False),
        Parameter("output_dir", value=str(out_dir)), *[Parameter(k, value=v) for k, v in params.items()]]))
    ilc.rig = rig
    out, err = io.StringIO(), io.StringIO()
    return run_iterate(ilc, out, err=err), out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def example_set(tmp_path_factory):
    """The example set run once, uninterrupted, on the default rig's model (no noise)."""
    from conftest import RosHarness
    root = tmp_path_factory.mktemp("example_set")
    ros = RosHarness()
    try:
        rig = ModelRig(noise_pct=0.0)
        code, out, err = _run_set(ros, root / "runs", rig, "ilc_example_set", drive_set="example")
    finally:
        ros.close()
    return {"code": code, "out": out, "err": err, "run": (root / "runs" / "latest").resolve(), "played": rig.played}


@pytest.mark.slow
def test_the_example_set_converges_on_one_identification_with_a_folder_and_a_summary_per_target(example_set):
    assert example_set["code"] == 0, example_set["out"] + example_set["err"]
    run = example_set["run"]
    assert example_set["played"].count("identification") == 1 and example_set["played"][0] == "identification"
    s = json.loads((run / "summary.json").read_text())
    assert s["kind"] == "drive_set" and s["converged"] and s["stop_reason"] == "converged"
    assert [t["name"] for t in s["targets"]] == ["rough_road", "pothole", "brake_corner"]
    assert [t["identification"] for t in s["targets"]] == [1, 0, 0]
    assert s["totals"]["identification"] == 1 and s["totals"]["converged"] == 3
    assert s["totals"]["playouts"] == sum(t["playouts"] for t in s["targets"]) == len(example_set["played"]) - 1
    assert all(t["signoff_held"] and t["worst_channel"] for t in s["targets"])
    assert s["totals"]["rig_time_s"] == pytest.approx(sum(t["rig_time_s"] for t in s["targets"]))
    assert (run / "frf.npz").is_file() and (run / SET_FILE).is_file() and (run / "foxglove_layout.json").is_file()
    assert set(s["outputs"]) == {SET_FILE, "foxglove_layout.json", "frf.npz", "01_rough_road", "02_pothole",
                                 "03_brake_corner"}
    for i, t in enumerate(s["targets"], 1):
        folder = run / t["folder"]
        ts = json.loads((folder / "summary.json").read_text())
        assert ts["drive_set"] == {"set": str(run), "name": t["name"], "index": i, "of": 3}
        assert ts["converged"] and ts["playouts"]["total"] == t["playouts"]
        steps = {st["step"]: st for st in ts["target_preparation"]["steps"]}
        assert steps["resample"]["applied"] and steps["units"]["applied"]      # 512 Hz kN files, 256 Hz N rig
        assert (folder / "drive_final.drv").is_file() and "## Drive set" in (folder / "report.md").read_text()
    tols = [json.loads((run / t["folder"] / "summary.json").read_text())["tolerance_pct"] for t in s["targets"]]
    assert tols == [1.0, 1.0, 2.0]                                               # the schedule's own tolerance
    layout = json.loads((run / "foxglove_layout.json").read_text())           # one layout opens every record
    assert all(json.loads((run / t["folder"] / "foxglove_layout.json").read_text()) == layout
               for t, tol in zip(s["targets"], tols) if tol == 1.0)
    assert "iterate: drive set: 3 of 3 targets converged" in example_set["out"]


def test_every_message_of_a_targets_record_carries_its_name(example_set):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    run = example_set["run"]
    with open(run / "02_pothole" / "campaign.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        by_topic: dict[str, list] = {}
        for _, channel, _, msg in reader.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append(msg)
    for topic in ("/campaign/drive", "/campaign/response", "/campaign/target", "/campaign/iteration_report",
                  "/campaign/drive_frames", "/campaign/response_frames"):
        assert by_topic[topic] and {m.header.frame_id for m in by_topic[topic]} == {"pothole"}, topic
    for topic in ("/campaign/events", "/campaign/parameters"):
        assert {json.loads(m.data).get("target") for m in by_topic[topic]} == {"pothole"}, topic
    assert all("pothole" in m.id for m in by_topic["/campaign/drive"])
    assert "/campaign/identification/drive_frames" not in by_topic                 # identified once, in target 1


def test_runs_list_and_show_understand_a_set(example_set, capsys):
    from ilc_drivefile.runs_cli import main
    run = example_set["run"]
    assert main(["list", str(run.parent)]) == 0
    lines = capsys.readouterr().out.splitlines()
    head = next(ln for ln in lines if ln.startswith(run.name))
    assert "set 3/3" in head
    assert [ln.split()[0] for ln in lines[lines.index(head) + 1:lines.index(head) + 4]] == \
        ["01_rough_road", "02_pothole", "03_brake_corner"]
    assert main(["show", str(run)]) == 0
    text = capsys.readouterr().out
    assert "drive set" in text and "totals: 3 of 3 converged" in text and "pothole" in text
    assert main(["show", str(run), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["kind"] == "drive_set" and info["totals"]["identification"] == 1
    assert main(["show", str(run / "02_pothole")]) == 0 and "converged at k" in capsys.readouterr().out
    assert main(["export", str(run), "-k", "1"]) == 2
    assert "is a drive set" in capsys.readouterr().err


@pytest.mark.slow
def test_a_set_that_failed_in_its_second_target_resumes_to_the_same_drives(ros, tmp_path, example_set):
    """The rig returns NaN in the second target (exit 3, the set's summary says so); resume:=latest
    keeps the first target, continues the second from its checkpoint, starts the third: the same
    iterations and final drives as the uninterrupted set, one identification in all."""
    from ilc_drivefile.core.files import read_time_history
    whole = example_set["run"]
    first = json.loads((whole / "summary.json").read_text())["targets"][0]["playouts"] + 1
    rig = FailingRig(fail_at=first + 3)                  # the third playout of the second target
    code, out, err = _run_set(ros, tmp_path / "runs", rig, "ilc_set_cut", drive_set="example")
    assert code == 3, out + err
    run = (tmp_path / "runs" / "latest").resolve()
    s = json.loads((run / "summary.json").read_text())
    assert s["failed"] and "target 2 (pothole)" in s["stop_reason"] and [t["status"] for t in s["targets"]] == \
        ["converged", "failed", "not run"]
    rig2 = ModelRig(noise_pct=0.0)
    code, out, err = _run_set(ros, tmp_path / "runs", rig2, "ilc_set_resumed", resume="latest")
    assert code == 0, out + err
    assert "target 1/3 rough_road: kept" in out and "pothole" in out and "resumed" in out
    assert rig2.played[0] == "iteration" and "identification" not in rig2.played
    a, b = (json.loads((r / "summary.json").read_text()) for r in (whole, run))
    assert b["converged"] and [t["playouts"] for t in b["targets"]] == [t["playouts"] for t in a["targets"]]
    for ta in a["targets"]:
        sa, sb = (json.loads((r / ta["folder"] / "summary.json").read_text()) for r in (whole, run))
        assert [i["k"] for i in sb["iterations"]] == [i["k"] for i in sa["iterations"]]
        for x, y in zip(sa["iterations"], sb["iterations"]):
            assert x["rms_error_pct"] == pytest.approx(y["rms_error_pct"], abs=1e-9)
        da, db = (read_time_history(r / ta["folder"] / "drive_final.csv").data for r in (whole, run))
        np.testing.assert_array_equal(db, da)


# -- over DDS: kill -9 in the middle of the second target, then resume ----------------------------
@pytest.mark.slow
def test_kill_9_in_the_second_target_then_resume_ends_with_the_uninterrupted_sets_drives(tmp_path, example_set):
    """rig_sim (no transducer noise) and iterate in their own processes: the example set killed with
    SIGKILL inside a playout of its second target and resumed with resume:=latest ends with the same
    iterations and final drives as the uninterrupted set (the in-process run of the same model), one
    identification for the whole set, the first target kept as it was."""
    import time
    from conftest import Rig, next_domain_id
    from ilc_drivefile.core.files import read_time_history
    from helpers.processes import Iterate
    domain = next_domain_id()
    rig = Rig(domain, "noise_pct:=0.0", "real_time_factor:=32.0", ns="/lab")
    params = ("drive_set:=example", "rig_namespace:=/lab", f"output_dir:={tmp_path / 'runs'}", "rig_timeout_s:=20.0")
    try:
        rig.wait_ready()
        it = Iterate(domain, *params)
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and it.proc.poll() is None:
            lines = list(it.out)
            second = [i for i, ln in enumerate(lines) if ln.startswith("drive set: target 2/3")]
            if second and any(ln.startswith("k=  1") for ln in lines[second[0]:]):
                break
            time.sleep(0.02)
        time.sleep(0.15)                                  # inside the second target's second iteration playout
        it.proc.kill()
        it.finish()
        run = (tmp_path / "runs" / "latest").resolve()
        assert not (run / "summary.json").exists(), "".join(it.out + it.err)
        first = json.loads((run / "01_rough_road" / "summary.json").read_text())
        first_mtime = (run / "01_rough_road" / "drive_final.csv").stat().st_mtime_ns
        assert (run / "02_pothole" / "checkpoint.npz").is_file() and not (run / "02_pothole" / "summary.json").exists()
        resumed = Iterate(domain, "resume:=latest", "rig_namespace:=/lab", f"output_dir:={tmp_path / 'runs'}",
                          "rig_timeout_s:=20.0")
        assert resumed.finish(timeout=240) == 0, "".join(resumed.out + resumed.err)
    finally:
        rig.stop()
    out = "".join(resumed.out)
    assert "target 1/3 rough_road: kept" in out and "identification: played" not in out
    assert (run / "01_rough_road" / "drive_final.csv").stat().st_mtime_ns == first_mtime
    whole = example_set["run"]
    a, b = (json.loads((r / "summary.json").read_text()) for r in (whole, run))
    assert b["converged"] and b["totals"]["identification"] == 1
    assert [t["playouts"] for t in b["targets"]] == [t["playouts"] for t in a["targets"]]
    assert json.loads((run / "01_rough_road" / "summary.json").read_text())["iterations"] == first["iterations"]
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(run / "02_pothole" / "campaign.mcap", "rb") as fh:             # the wire copies name the target too
        ids = [m.id for _, _, _, m in make_reader(fh, decoder_factories=[DecoderFactory()])
               .iter_decoded_messages(topics=["/rig/drive"])]
    assert ids and all("-pothole-" in i for i in ids)
    for ta in a["targets"]:
        sa, sb = (json.loads((r / ta["folder"] / "summary.json").read_text()) for r in (whole, run))
        assert [i["k"] for i in sb["iterations"]] == [i["k"] for i in sa["iterations"]]
        for x, y in zip(sa["iterations"], sb["iterations"]):
            assert x["rms_error_pct"] == pytest.approx(y["rms_error_pct"], abs=1e-6)
        da, db = (read_time_history(r / ta["folder"] / "drive_final.csv").data for r in (whole, run))
        np.testing.assert_allclose(db, da, rtol=0, atol=1e-6 * np.abs(da).max())


def test_a_bad_set_is_refused_in_one_line_before_anything_is_played(ros, tmp_path, example_set):
    """A schedule that cannot be read, a target whose floor is above its tolerance (the example's
    rough road without its band filter: every target is checked before the first playout), a target
    and a resume naming a target's folder: exit 2, one line, nothing played; and, in the parameter
    table, a target file besides the set and a drift high-pass above the band."""
    from ilc_drivefile.core.driveset import example_schedule
    here = example_schedule().parent
    folder = example_set["run"] / "02_pothole"
    cases = [({"drive_set": str(tmp_path / "none.yaml")}, "none.yaml: drive_set: cannot read the schedule"),
             ({"drive_set": f"{here / 'brake_corner.rsp'},{here / 'rough_road.rsp'}",
               "tolerance_pct": 2.0}, "rough_road.rsp: channel Fz_vert: 3.52 % of its RMS lies above"),
             ({"resume": str(folder)}, f"is a target of the drive set in {folder.parent}: resume the set")]
    for i, (params, text) in enumerate(cases):
        rig = ModelRig(noise_pct=0.0)
        code, out, err = _run_set(ros, tmp_path / f"runs{i}", rig, f"ilc_bad_set_{i}", **params)
        assert code == 2 and rig.played == [], (params, out, err)
        (line,) = err.splitlines()
        assert line.startswith("iterate: error: ") and text in line, line
        assert not (tmp_path / f"runs{i}").exists()
    from ilc_drivefile.parameters import ParameterError, settings_from_values
    with pytest.raises(ParameterError, match="parameter target_file: 'x.rsp' with drive_set 'example'"):
        settings_from_values({"drive_set": "example", "target_file": "x.rsp"})
    with pytest.raises(ParameterError, match="parameter target_highpass_hz: 0.5 Hz is above band_low_hz"):
        settings_from_values({"target_highpass_hz": 0.5})


@pytest.mark.slow
def test_a_stop_in_the_second_target_exits_130_naming_the_set_to_resume(ros, tmp_path):
    """SIGINT's stop request during the second target: its playout is not started, the target's and
    the set's summaries say so, the error line names the set for resume:=, and the set resumes."""
    import signal
    from ilc_drivefile.core.campaign import Observer
    from ilc_drivefile.iterate import run_iterate
    from ilc_drivefile.node import IlcNode
    from ilc_drivefile.stop import StopRequest

    stop = StopRequest()

    class StopAtSecondTarget(Observer):
        def __init__(self):
            self.initials = 0

        def iteration_done(self, record, converged):
            self.initials += record.iteration == 0
            if self.initials == 2 and record.iteration == 1:
                stop.request("stopped by SIGINT", signal.SIGINT)

    ilc = ros.add(IlcNode(context=ros.context, node_name="ilc_set_stop", stop=stop, parameter_overrides=[Parameter("report_every_iteration", value=False),
        Parameter("output_dir", value=str(tmp_path / "runs")), Parameter("drive_set", value="example")]))
    ilc.rig = ModelRig(noise_pct=0.0)
    out, err = io.StringIO(), io.StringIO()
    assert run_iterate(ilc, out, (StopAtSecondTarget(),), err=err, stop=stop) == 130, out.getvalue() + err.getvalue()
    run = (tmp_path / "runs" / "latest").resolve()
    (line,) = err.getvalue().splitlines()
    assert "campaign stopped: stopped by SIGINT" in line and line.endswith(f"resume:={run}")
    s = json.loads((run / "summary.json").read_text())
    assert [t["status"] for t in s["targets"]] == ["converged", "stopped", "not run"]
    assert "target 2 (pothole) ended the set (exit status 130)" in s["stop_reason"]
    code, out2, err2 = _run_set(ros, tmp_path / "runs", ModelRig(noise_pct=0.0), "ilc_set_stop_resumed",
                                resume="latest")
    assert code == 0, out2 + err2
    assert json.loads((run / "summary.json").read_text())["totals"]["converged"] == 3


@pytest.mark.slow
def test_a_set_on_a_reused_identification_plays_none(ros, tmp_path, example_set):
    """frf_from:= serves the whole set: no target identifies, the set's summary counts none."""
    from ilc_drivefile.core.driveset import example_schedule
    rig = ModelRig(noise_pct=0.0)
    files = ",".join(str(example_schedule().parent / f) for f in ("brake_corner.rsp", "pothole.rsp"))
    code, out, err = _run_set(ros, tmp_path / "runs", rig, "ilc_set_frf_from", drive_set=files, tolerance_pct=2.0,
                              target_band_filter=True, frf_from=str(example_set["run"] / "frf.npz"))
    assert code == 0, out + err
    assert "identification" not in rig.played and rig.played.count("initial") == 2
    s = json.loads((tmp_path / "runs" / "latest" / "summary.json").read_text())
    assert s["totals"]["identification"] == 0 and s["totals"]["converged"] == 2
    assert not (tmp_path / "runs" / "latest" / "frf.npz").exists()
