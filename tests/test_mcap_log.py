"""The campaign's MCAP record: rosbag2-style ros2msg schemas, cdr messages, every playout read back
without rclpy, and a record that survives SIGKILL."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, road_like_target

pytest.importorskip("rig_msgs.msg")   # the built interfaces (ros2_ws/install) must be on the path

FS = 256.0
DELIM = "=" * 80


def _small_config(**kw):
    from ilc_drivefile.core.campaign import CampaignConfig
    from ilc_drivefile.core.campaign import QnilcOptions
    base = dict(method="qnilc", qnilc=QnilcOptions(), identification_s=16.0, nfft=256, max_iterations=2,
                tolerance_pct=1e-3)
    base.update(kw)
    return CampaignConfig(**base)


class Recorder:
    """Keeps every playout and report the runner announces, to compare with the record."""

    def __init__(self):
        self.playouts = []
        self.records = []
        self.estimate = None

    def playout_started(self, purpose, iteration, drive):
        pass

    def playout_done(self, p):
        self.playouts.append(p)

    def identification_done(self, est):
        self.estimate = est

    def iteration_done(self, rec, converged):
        self.records.append(rec)

    def checkpoint(self, state):
        pass


class FanOut:
    def __init__(self, *obs):
        self.obs = obs

    def __getattr__(self, name):
        return lambda *a: [getattr(o, name)(*a) for o in self.obs]


def _logger(path, rig, target, **kw):
    from ilc_drivefile.mcap_log import McapCampaignLogger
    return McapCampaignLogger(path, campaign_id="cafe0001", channel_names=rig.response_channels,
                              units=rig.response_units, drive_channels=rig.drive_channels,
                              drive_units=rig.drive_units, sample_rate=rig.sample_rate, target=target,
                              parameters={"method": "qnilc", "tolerance_pct": 1e-3, "note": "test"},
                              start_time_ns=1_700_000_000 * 10**9, **kw)


def _read_all(path):
    """Every message decoded by mcap_ros2 (pure Python, no rclpy): {topic: [(log_time, msg)]}."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return header, summary, out


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    from ilc_drivefile.core.campaign import run_campaign
    from rig_sim.core.published import benign_linear_rig
    rig = benign_linear_rig()
    target = road_like_target(4.0)
    path = tmp_path_factory.mktemp("mcap") / "campaign.mcap"
    logger = _logger(path, rig, target)
    rec = Recorder()
    result = run_campaign(rig, target, _small_config(), FanOut(logger, rec))
    info = logger.close(result)
    return {"rig": rig, "target": target, "path": path, "rec": rec, "result": result, "logger": logger,
            "info": info}


# -- schemas --------------------------------------------------------------------------------
def _share_msg(pkg, name):
    from ament_index_python.packages import get_package_share_directory
    return (Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg").read_text()


def test_schema_text_is_the_rosbag2_concatenation():
    from ilc_drivefile.mcap_log import message_definition
    text = message_definition("rig_msgs/msg/TimeHistory")
    assert text.endswith("\n")
    parts = text.split("\n" + DELIM + "\n")
    assert parts[0] == _share_msg("rig_msgs", "TimeHistory")
    names = [p.split("\n", 1)[0] for p in parts[1:]]
    assert names == ["MSG: rig_msgs/Channel", "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    for part, (pkg, name) in zip(parts[1:], [("rig_msgs", "Channel"), ("std_msgs", "Header"),
                                             ("builtin_interfaces", "Time")]):
        assert part.split("\n", 1)[1] == _share_msg(pkg, name)
    for line in text.splitlines():
        if line.startswith("="):
            assert line == DELIM
    # every type the logger writes parses with mcap_ros2's own parser, all dependencies found
    from mcap_ros2._dynamic import generate_dynamic
    from ilc_drivefile.mcap_log import TOPICS
    for type_name in set(TOPICS.values()):
        generate_dynamic(type_name, message_definition(type_name))


def test_header_schemas_channels_and_chunks(campaign):
    header, summary, _ = _read_all(campaign["path"])
    assert header.profile == "ros2"
    names = sorted(s.name for s in summary.schemas.values())
    assert len(names) == len(set(names))           # one schema per message type
    assert {"rig_msgs/msg/TimeHistory", "rig_msgs/msg/SampleFrame", "rig_msgs/msg/IterationReport",
            "std_msgs/msg/Float64MultiArray", "std_msgs/msg/String"} <= set(names)
    from ilc_drivefile.mcap_log import message_definition
    for s in summary.schemas.values():
        assert s.encoding == "ros2msg" and s.data.decode() == message_definition(s.name)
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    # flushed per playout: at least one chunk per playout
    assert len(summary.chunk_indexes) >= len(campaign["rec"].playouts)


def test_every_playout_reads_back_with_its_values(campaign):
    rec, result, target = campaign["rec"], campaign["result"], campaign["target"]
    _, _, msgs = _read_all(campaign["path"])
    assert result.playouts["estimating"] == 2 and len(rec.playouts) == 1 + 1 + 2 + 2
    drives = [m for _, m in msgs["/campaign/drive"]]
    responses = [m for _, m in msgs["/campaign/response"]]
    assert len(drives) == len(responses) == len(rec.playouts)
    codes = {"identification": 1, "initial": 2, "estimating": 3, "iteration": 4, "rejected": 5}
    lead = None
    for p, d, r in zip(rec.playouts, drives, responses):
        assert (d.purpose, d.iteration, d.kind) == (codes[p.purpose], p.iteration, 0)
        assert (r.purpose, r.iteration, r.kind, r.id) == (codes[p.purpose], p.iteration, 1, d.id)
        np.testing.assert_array_equal(np.stack([c.samples for c in d.channels], 1), p.drive)
        np.testing.assert_array_equal(np.stack([c.samples for c in r.channels], 1), p.response)
        assert [c.name for c in d.channels] == campaign["rig"].drive_channels
        assert [c.unit for c in r.channels] == campaign["rig"].response_units
        assert d.sample_rate == FS
        if p.purpose != "identification":
            lead = (p.drive.shape[0] - target.shape[0]) // 2
    # errors: target (zero in the lead-in/out) minus response, every non-identification playout
    errors = {m.id: m for _, m in msgs["/campaign/error"]}
    for p, d in zip(rec.playouts, drives):
        if p.purpose == "identification":
            assert d.id + "/error" not in errors
            continue
        ext = np.zeros_like(p.response)
        ext[lead:lead + target.shape[0]] = target
        np.testing.assert_array_equal(np.stack([c.samples for c in errors[d.id + "/error"].channels], 1),
                                      ext - p.response)
    # iteration reports: one per iteration, the errors the runner computed
    reports = [m for _, m in msgs["/campaign/iteration_report"]]
    assert [m.iteration for m in reports] == [r.iteration for r in result.iterations]
    for m, r in zip(reports, result.iterations):
        np.testing.assert_array_equal(m.rms_error_pct, r.rms_error_pct)
        assert m.campaign_id == "cafe0001" and m.method == "qnilc"
    # FRF: (F, M, N, re/im) with its layout; coherence (F, M)
    (_, frf), = msgs["/campaign/frf"]
    dims = [(d.label, d.size) for d in frf.layout.dim]
    est = rec.estimate
    assert dims == [("frequency", est.freqs.size), ("response", 3), ("drive", 3), ("re_im", 2)]
    arr = np.asarray(frf.data).reshape([s for _, s in dims])
    np.testing.assert_array_equal(arr[..., 0] + 1j * arr[..., 1], est.frf)
    (_, coh), = msgs["/campaign/coherence"]
    np.testing.assert_array_equal(np.asarray(coh.data).reshape(est.coherence.shape), est.coherence)
    (_, freqs), = msgs["/campaign/frf_freqs"]
    np.testing.assert_array_equal(freqs.data, est.freqs)
    (_, params), = msgs["/campaign/parameters"]
    assert json.loads(params.data)["parameters"]["note"] == "test"


def test_sample_frames_place_each_iteration_on_its_own_window(campaign):
    rec, target, info = campaign["rec"], campaign["target"], campaign["info"]
    _, _, msgs = _read_all(campaign["path"])
    t_start, origin, window = info["t_start_ns"], info["iteration_origin_s"], info["window_s"]
    n_rec = rec.playouts[1].drive.shape[0]
    assert window == np.ceil(n_rec / FS + 2.0) and origin == np.ceil(16.0 + 2.0)
    accepted = [p for p in rec.playouts if p.purpose in ("initial", "iteration")]
    frames = msgs["/campaign/response_frames"]
    assert len(frames) == n_rec * len(accepted)
    for j, p in enumerate(accepted):
        chunk = frames[j * n_rec:(j + 1) * n_rec]
        assert {m.iteration for _, m in chunk} == {p.iteration}
        np.testing.assert_array_equal(np.array([m.values for _, m in chunk]), p.response)
        t0 = t_start + int((origin + p.iteration * window) * 1e9)
        expect = t0 + np.round(np.arange(n_rec) * 1e9 / FS).astype(np.int64)
        stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in chunk])
        np.testing.assert_array_equal(stamps, expect)
        np.testing.assert_array_equal(np.array([lt for lt, _ in chunk]), expect)   # log time = stamp
    # the target once per iteration window, the estimating playouts on their own topics
    tf = msgs["/campaign/target_frames"]
    assert len(tf) == n_rec * len(accepted)
    lead = (n_rec - target.shape[0]) // 2
    np.testing.assert_array_equal(np.array([m.values for _, m in tf[:n_rec]])[lead:lead + target.shape[0]], target)
    est = [p for p in rec.playouts if p.purpose == "estimating"]
    ef = msgs["/campaign/estimating/response_frames"]
    np.testing.assert_array_equal(np.array([m.values for _, m in ef]), np.concatenate([p.response for p in est]))
    idf = msgs["/campaign/identification/drive_frames"]
    np.testing.assert_array_equal(np.array([m.values for _, m in idf]), rec.playouts[0].drive)
    # the convergence: reports stamped at the start of their iteration's window
    for lt, m in msgs["/campaign/iteration_report"]:
        assert lt == t_start + int((origin + m.iteration * window) * 1e9)


@pytest.mark.parametrize("hook", [True, False], ids=["playout_rejected", "inferred"])
def test_a_rejected_step_goes_to_the_rejected_topics(tmp_path, hook):
    """The runner says a step was rejected with playout_rejected; a fan-out that does not
    forward that hook still shows it by playing the same iteration again."""
    from ilc_drivefile.core.campaign import IterationRecord, Playout
    from rig_sim.core.published import benign_linear_rig
    rig = benign_linear_rig()
    target = road_like_target(2.0)
    lg = _logger(tmp_path / "r.mcap", rig, target)
    n = target.shape[0] + 2 * 256
    rng = np.random.default_rng(0)
    seq = [("initial", 0), ("estimating", 1), ("iteration", 1), ("iteration", 1)]
    played = []
    for purpose, k in seq:
        u, y = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
        lg.playout_started(purpose, k, u)
        lg.playout_done(Playout(purpose, k, u, y, 0.01))
        played.append((purpose, k, u))
        if hook and purpose == "iteration" and len(played) == 3:
            lg.playout_rejected(Playout("rejected", k, u, y, 0.01))
        if purpose == "initial" or (purpose == "iteration" and len(played) == 4):
            lg.iteration_done(IterationRecord(k, np.ones(3), 0.5, True, {"initial": 1}, u, y), False)
    lg.close()
    _, _, msgs = _read_all(tmp_path / "r.mcap")
    purposes = [(m.purpose, m.iteration) for _, m in msgs["/campaign/drive"]]
    assert purposes == [(2, 0), (3, 1), (5, 1), (4, 1)]
    rej = np.array([m.values for _, m in msgs["/campaign/rejected/drive_frames"]])
    np.testing.assert_array_equal(rej, played[2][2])
    acc = np.array([m.values for _, m in msgs["/campaign/drive_frames"]])
    np.testing.assert_array_equal(acc[n:], played[3][2])


def test_ros_side_status_and_interlock(tmp_path):
    from rig_msgs.msg import PlayoutResult, RigStatus, TimeHistory
    from rig_sim.core.published import benign_linear_rig
    rig = benign_linear_rig()
    lg = _logger(tmp_path / "s.mcap", rig, road_like_target(2.0))
    lg.log_rig_status(RigStatus(rig_name="linear", state=RigStatus.STATE_IDLE))
    lg.log_playout_result(TimeHistory(id="x-0001-initial"),
                          PlayoutResult(drive_id="x-0001-initial", result=PlayoutResult.RESULT_TRIPPED,
                                        channel="Fz_vert", reason="|y| 7e4 above limit 6e4"))
    lg.log_rig_status(RigStatus(rig_name="linear", state=RigStatus.STATE_TRIPPED, channel="Fz_vert",
                                reason="limit", drive_id="x-0001-initial"))
    lg.close()
    _, _, msgs = _read_all(tmp_path / "s.mcap")
    assert [m.state for _, m in msgs["/rig/status"]] == [0, 2]
    (_, res), = msgs["/rig/playout_result"]
    assert res.result == 1 and res.channel == "Fz_vert"
    events = [json.loads(m.data) for _, m in msgs["/campaign/events"]]
    trips = [e for e in events if e["event"] == "interlock"]
    assert [e["source"] for e in trips] == ["rig/playout_result", "rig/status"]
    assert trips[0]["reason"].startswith("|y| 7e4")


def test_layout_file_matches_the_generator():
    from ilc_drivefile.mcap_log import foxglove_layout
    path = REPO / "foxglove" / "campaign_layout.json"
    layout = json.loads(path.read_text())
    assert layout == foxglove_layout(["Fx_long", "Fy_lat", "Fz_vert"], ["drive_Fx", "drive_Fy", "drive_Z"])
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    for topic in ("/campaign/target_frames", "/campaign/response_frames", "/campaign/error_frames",
                  "/campaign/drive_frames", "/campaign/iteration_report"):
        assert any(p.startswith(topic + ".") for p in paths), topic


# -- crash ----------------------------------------------------------------------------------
CHILD = textwrap.dedent("""
    import sys, time
    sys.path[:0] = {paths!r}
    from conftest import road_like_target
    from rig_sim.core.published import benign_linear_rig
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from ilc_drivefile.mcap_log import McapCampaignLogger

    class SlowRig:
        def __init__(self):
            self.rig = benign_linear_rig()
            self.sample_rate = self.rig.sample_rate
            self.drive_limits = self.rig.drive_limits
            self.drive_channels = self.rig.drive_channels
        def play(self, drive):
            time.sleep(0.25)
            return self.rig.play(drive)

    class Announce:
        def playout_started(self, *a): pass
        def identification_done(self, *a): pass
        def iteration_done(self, *a): pass
        def checkpoint(self, *a): pass
        def playout_done(self, p):
            print("PLAYOUT", p.purpose, p.iteration, flush=True)

    class Fan:
        def __init__(self, *o): self.o = o
        def __getattr__(self, n): return lambda *a: [getattr(x, n)(*a) for x in self.o]

    rig = SlowRig()
    target = road_like_target(4.0)
    lg = McapCampaignLogger({path!r}, campaign_id="kill", channel_names=rig.rig.response_channels,
                            units=rig.rig.response_units, drive_channels=rig.drive_channels,
                            drive_units=rig.rig.drive_units, sample_rate=rig.sample_rate, target=target,
                            parameters={{}}, start_time_ns=1_700_000_000 * 10**9,
                            chunk_size=64 << 20)   # only the flush per playout closes chunks
    cfg = CampaignConfig(method="classical", identification_s=16.0, nfft=256, max_iterations=30,
                         tolerance_pct=1e-6)
    run_campaign(rig, target, cfg, Fan(lg, Announce()))
    lg.close()
    print("FINISHED", flush=True)
""")


def test_sigkill_mid_campaign_leaves_readable_chunks(tmp_path):
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from rig_sim.core.published import benign_linear_rig

    path = tmp_path / "killed.mcap"
    paths = [str(REPO / "tests"), str(REPO / "ros2_ws/src/ilc_drivefile"), str(REPO / "ros2_ws/src/rig_sim")]
    child = subprocess.Popen([sys.executable, "-c", CHILD.format(paths=paths, path=str(path))],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    try:
        deadline = time.monotonic() + 60
        while len(seen) < 4 and time.monotonic() < deadline:
            line = child.stdout.readline()
            if not line:
                break
            if line.startswith("PLAYOUT"):
                seen.append(line.split()[1:])
        assert len(seen) >= 4, f"child did not get going: {child.stderr.read() if child.poll() is not None else ''}"
        time.sleep(0.1)                      # inside the next playout's sleep
        child.send_signal(signal.SIGKILL)
    finally:
        child.kill()
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    assert b"FINISHED" not in path.read_bytes()

    # no footer and no summary: the indexed reader cannot open it ...
    with open(path, "rb") as fh, pytest.raises(Exception):
        make_reader(fh).get_summary()
    # ... a non-seeking reader reads every completed chunk, up to where the file stops
    drives = []
    with open(path, "rb") as fh:
        reader = NonSeekingReader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        try:
            for _, channel, _, msg in reader.iter_decoded_messages(topics=["/campaign/drive"], log_time_order=False):
                drives.append(msg)
        except Exception:
            pass                              # the torn tail
    # every playout announced before the kill is there (the one in progress is lost)
    assert len(drives) >= len(seen) >= 4
    # the same campaign in process (the rig and the noise are seeded): the values are the ones logged
    rec = Recorder()
    cfg = CampaignConfig(method="classical", identification_s=16.0, nfft=256, max_iterations=len(drives),
                         tolerance_pct=1e-6)
    run_campaign(benign_linear_rig(), road_like_target(4.0), cfg, rec)
    for d, p in zip(drives, rec.playouts):
        np.testing.assert_array_equal(np.stack([c.samples for c in d.channels], 1), p.drive)

    # and the project's own reader says it is cut short, reading the same prefix
    from ilc_drivefile.runs_cli import iter_record
    status = {}
    ours = [m for _, _, m in iter_record(path, {"/campaign/drive"}, status)]
    assert status["truncated"] and [m.id for m in ours] == [m.id for m in drives]


def test_reader_survives_a_cut_at_any_point(campaign, tmp_path):
    from ilc_drivefile.runs_cli import iter_record
    data = campaign["path"].read_bytes()
    full = [m.id for _, _, m in iter_record(campaign["path"], {"/campaign/drive"})]
    for frac in (0.05, 0.3, 0.55, 0.8, 0.999):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[:int(len(data) * frac)])
        st = {}
        ids = [m.id for _, _, m in iter_record(cut, {"/campaign/drive"}, st)]
        assert st["truncated"] and ids == full[:len(ids)]


# -- over ROS: what iterate wires --------------------------------------------------------------
def test_attach_campaign_record_over_ros_logs_the_wire_and_an_interlock(ros, tmp_path):
    import io
    from rclpy.parameter import Parameter
    from ilc_drivefile.core.campaign import run_campaign
    from ilc_drivefile.core.records import TimeHistory
    from ilc_drivefile.mcap_log import attach_campaign_record
    from ilc_drivefile.node import IlcNode
    from rig_sim.node import RigSimNode

    target = road_like_target(4.0)
    peak = np.abs(target).max(axis=0)
    ros.add(RigSimNode(context=ros.context, parameter_overrides=[
        Parameter("rig", value="linear"), Parameter("response_limits", value=[float(v) for v in 0.6 * peak])]))
    ilc = ros.add(IlcNode(context=ros.context, parameter_overrides=[Parameter("gain", value=1.0)]))
    info = ilc.rig.wait_for_rig(10.0)
    th = TimeHistory(data=target, sample_rate=info.sample_rate, channel_names=tuple(info.response_channels),
                     units=tuple(info.response_units))
    from dataclasses import replace
    cfg = replace(ilc.settings.config, method="classical", identification_s=16.0, identification_level=0.005, nfft=256)
    out = io.StringIO()
    observers, finish = attach_campaign_record(ilc, tmp_path, th, info, ilc.settings, out=out)
    result = run_campaign(ilc.rig, target, cfg, FanOut(*observers))
    assert result.failed and "tripped" in result.stop_reason
    extra = finish(result)
    assert finish(result) is extra                      # idempotent
    json.dumps(extra, allow_nan=False)
    assert out.getvalue() == ""                         # not a terminal: no progress line
    assert (tmp_path / "foxglove_layout.json").exists() and (tmp_path / "report.md").exists()
    assert set(extra) >= {"mcap", "report", "foxglove_layout"}
    _, _, msgs = _read_all(tmp_path / "campaign.mcap")
    wire = [m.id for _, m in msgs["/rig/drive"]]
    logged = [m.id for _, m in msgs["/campaign/drive"]]
    assert logged == wire[:len(logged)] and len(wire) == len(logged) + 1   # the tripped one: wire only
    assert msgs["/rig/playout_result"][-1][1].result == 1                  # RESULT_TRIPPED
    assert msgs["/rig/status"]
    events = [json.loads(m.data) for _, m in msgs["/campaign/events"]]
    trip = [e for e in events if e["event"] == "interlock" and e["source"] == "rig/playout_result"]
    assert trip and trip[0]["drive_id"] == wire[-1]
    closed = [e for e in events if e["event"] == "campaign_closed"]
    assert closed and closed[0]["failed"] is True
