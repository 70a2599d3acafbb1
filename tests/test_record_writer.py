"""The campaign record written by CampaignRecorder: rosbag2-style ros2msg schemas, cdr messages,
QoS metadata, opened by the standard mcap readers (seeking and not) and read back without rclpy."""
from __future__ import annotations

import errno
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, road_like_target

pytest.importorskip("rig_msgs.msg")   # the built interfaces (ros2_ws/install) must be on the path

FS = 256.0
DELIM = "=" * 80
T_START = 1_700_000_000 * 10**9


def small_config(**kw):
    from ilc_drivefile.core.campaign import CampaignConfig, QnilcOptions
    base = dict(method="qnilc", qnilc=QnilcOptions(), identification_s=16.0, nfft=256, max_iterations=2,
                tolerance_pct=1e-3)
    base.update(kw)
    return CampaignConfig(**base)


class Keep:
    """Keeps every playout and report the runner announces, to compare with the record."""

    def __init__(self):
        self.playouts, self.records, self.estimate = [], [], None

    def playout_started(self, purpose, iteration, drive):
        pass

    def playout_done(self, p):
        self.playouts.append((p.purpose, p.iteration, p.drive.copy(), p.response.copy()))

    def playout_rejected(self, p):
        pass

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


def recorder(path, rig, target, **kw):
    from ilc_drivefile.record.writer import CampaignRecorder
    return CampaignRecorder(path, campaign_id="cafe0001", channel_names=rig.response_channels,
                            units=rig.response_units, drive_channels=rig.drive_channels, drive_units=rig.drive_units,
                            sample_rate=rig.sample_rate, target=target, parameters={"method": "qnilc", "note": "test"},
                            tolerance_pct=1e-3, rig_name="linear", start_time_ns=T_START, **kw)


def read_all(path, seeking=True):
    """Every message decoded by mcap_ros2 (no rclpy), through make_reader: {topic: [(log_time, msg)]}."""
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory
    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()]) if seeking else \
            NonSeekingReader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=seeking):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def f32(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def array_of(msg):
    return np.stack([np.asarray(c.samples) for c in msg.channels], 1)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    from ilc_drivefile.core.campaign import run_campaign
    from rig_sim.core.published import benign_linear_rig
    rig = benign_linear_rig()
    target = road_like_target(4.0)
    path = tmp_path_factory.mktemp("mcap") / "campaign.mcap"
    rec = recorder(path, rig, target)
    keep = Keep()
    result = run_campaign(rig, target, small_config(), FanOut(rec, keep))
    info = rec.close(result)
    return {"rig": rig, "target": target, "path": path, "keep": keep, "result": result, "info": info,
            "msgs": read_all(path)}


# -- schemas and CDR -------------------------------------------------------------------------
def _share_msg(pkg, name):
    from ament_index_python.packages import get_package_share_directory
    return (Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg").read_text()


def test_schema_text_is_the_rosbag2_concatenation():
    from mcap_ros2._dynamic import generate_dynamic
    from ilc_drivefile.record.schema import message_definition
    from ilc_drivefile.record.topics import TOPICS
    text = message_definition("rig_msgs/msg/TimeHistory")
    assert text.endswith("\n")
    parts = text.split("\n" + DELIM + "\n")
    assert parts[0] == _share_msg("rig_msgs", "TimeHistory")
    names = [p.split("\n", 1)[0] for p in parts[1:]]
    assert names == ["MSG: rig_msgs/Channel", "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    for part, (pkg, name) in zip(parts[1:], [("rig_msgs", "Channel"), ("std_msgs", "Header"),
                                             ("builtin_interfaces", "Time")]):
        assert part.split("\n", 1)[1] == _share_msg(pkg, name)
    assert all(line == DELIM for line in text.splitlines() if line.startswith("="))
    for type_name, _ in set(TOPICS.values()):   # every type parses with mcap_ros2's own parser
        generate_dynamic(type_name, message_definition(type_name))


@pytest.mark.parametrize("n,c,rid,rig", [(10, 3, "abc", "x"), (0, 2, "", ""), (7, 1, "abcd-0001-iteration", "rig"),
                                         (5, 0, "q", "")])
def test_hand_made_cdr_is_what_rclpy_reads(n, c, rid, rig):
    from rclpy.serialization import deserialize_message
    from rig_msgs.msg import SampleFrame, TimeHistory
    from ilc_drivefile.record import cdr
    from ilc_drivefile.record.reader import time_history
    d = np.random.default_rng(n + c).standard_normal((n, c))
    names, units = [f"ch{i}" * (i + 1) for i in range(c)], ["N" * i for i in range(c)]
    size, bufs = cdr.time_history(stamp_ns=T_START + 123_456_789, record_id=rid, rig_name=rig, kind=1, purpose=4,
                                  iteration=3, sample_rate=256.0, names=names, units=units, data=d, frame_id="f")
    data = b"".join(bytes(b) for b in bufs)
    assert len(data) == size
    m = deserialize_message(data, TimeHistory)
    assert (m.id, m.rig_name, m.kind, m.purpose, m.iteration, m.sample_rate) == (rid, rig, 1, 4, 3, 256.0)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (T_START // 10**9, 123_456_789, "f")
    assert [ch.name for ch in m.channels] == names and [ch.unit for ch in m.channels] == units
    for i, ch in enumerate(m.channels):
        np.testing.assert_array_equal(np.asarray(ch.samples), d[:, i])
    ours = time_history(data)
    assert (ours.id, ours.names, ours.units) == (rid, names, units) and ours.data.shape == (n if c else 0, c)
    frames = cdr.sample_frames(T_START + np.array([5, 1_500_000_000]), d[:2] if n >= 2 else np.zeros((2, c)),
                               drive_id=rid, iteration=-1)
    for i in range(2):
        f = deserialize_message(frames[i].tobytes(), SampleFrame)
        assert f.drive_id == rid and f.iteration == -1 and len(f.values) == c
        assert f.header.stamp.sec * 10**9 + f.header.stamp.nanosec == T_START + [5, 1_500_000_000][i]


# -- the file ---------------------------------------------------------------------------------
def test_standard_readers_open_the_record(campaign):
    from mcap.reader import make_reader
    from rig_contract import qos
    from ilc_drivefile.record.schema import message_definition
    from ilc_drivefile.record.topics import TOPICS
    with open(campaign["path"], "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    names = [s.name for s in summary.schemas.values()]
    assert len(names) == len(set(names))
    assert {"rig_msgs/msg/TimeHistory", "rig_msgs/msg/SampleFrame", "rig_msgs/msg/IterationReport",
            "std_msgs/msg/Float64MultiArray", "std_msgs/msg/String"} <= set(names)
    for s in summary.schemas.values():
        assert s.encoding == "ros2msg" and s.data.decode() == message_definition(s.name)
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert len(summary.chunk_indexes) >= 3 * len(campaign["keep"].playouts)   # frames, drive, response each
    for ch in summary.channels.values():     # the QoS each topic is offered with
        assert ch.metadata["offered_qos_profiles"] == qos.qos_yaml(getattr(qos, TOPICS[ch.topic][1]))
    by_topic = {c.topic: c for c in summary.channels.values()}
    assert "durability: 1" in by_topic["/campaign/target"].metadata["offered_qos_profiles"]      # latched
    assert "durability: 2" in by_topic["/campaign/drive"].metadata["offered_qos_profiles"]       # volatile
    counts = campaign["info"]["messages"]
    assert summary.statistics.message_count == sum(counts.values())
    # seeking, in log-time order, and linear with CRC checks: the same messages
    seeking, linear = campaign["msgs"], read_all(campaign["path"], seeking=False)
    assert {t: len(v) for t, v in seeking.items()} == {t: len(v) for t, v in linear.items()} == counts
    for topic, items in seeking.items():
        assert [lt for lt, _ in items] == sorted(lt for lt, _ in linear[topic])


def test_every_playout_reads_back_with_its_values(campaign):
    keep, result, target, msgs = campaign["keep"], campaign["result"], campaign["target"], campaign["msgs"]
    assert result.playouts["estimating"] == 2 and len(keep.playouts) == 1 + 1 + 2 + 2
    drives = [m for _, m in msgs["/campaign/drive"]]
    responses = [m for _, m in msgs["/campaign/response"]]
    assert len(drives) == len(responses) == len(keep.playouts)
    codes = {"identification": 1, "initial": 2, "estimating": 3, "iteration": 4, "rejected": 5}
    for (purpose, k, u, y), d, r in zip(keep.playouts, drives, responses):
        assert (d.purpose, d.iteration, d.kind, d.rig_name) == (codes[purpose], k, 0, "linear")
        assert (r.purpose, r.iteration, r.kind, r.id) == (codes[purpose], k, 1, d.id)
        np.testing.assert_array_equal(array_of(d), f32(u))      # float32 precision, as documented
        np.testing.assert_array_equal(array_of(r), f32(y))
        assert [c.name for c in d.channels] == campaign["rig"].drive_channels
        assert [c.unit for c in r.channels] == campaign["rig"].response_units and d.sample_rate == FS
    assert "/campaign/error" not in msgs                          # full errors only on request
    (_, tmsg), = msgs["/campaign/target"]
    np.testing.assert_array_equal(array_of(tmsg), f32(target))    # at the record's precision
    reports = [m for _, m in msgs["/campaign/iteration_report"]]
    assert [m.iteration for m in reports] == [r.iteration for r in result.iterations]
    for m, r in zip(reports, result.iterations):
        np.testing.assert_array_equal(m.rms_error_pct, r.rms_error_pct)
        assert m.campaign_id == "cafe0001" and m.method == "qnilc" and m.drive_id.startswith("cafe0001-")
    (_, frf), = msgs["/campaign/frf"]
    dims = [(d.label, d.size) for d in frf.layout.dim]
    est = keep.estimate
    assert dims == [("frequency", est.freqs.size), ("response", 3), ("drive", 3), ("re_im", 2)]
    arr = np.asarray(frf.data).reshape([s for _, s in dims])
    np.testing.assert_array_equal(arr[..., 0] + 1j * arr[..., 1], est.frf)
    (_, coh), = msgs["/campaign/coherence"]
    np.testing.assert_array_equal(np.asarray(coh.data).reshape(est.coherence.shape), est.coherence)
    (_, params), = msgs["/campaign/parameters"]
    p = json.loads(params.data)
    assert p["parameters"]["note"] == "test" and p["precision"] == "float32" and p["frame_bucket"] == 11


def test_frames_draw_each_iteration_in_its_own_window(campaign):
    from ilc_drivefile.record.frames import envelope
    keep, target, info, msgs = campaign["keep"], campaign["target"], campaign["info"], campaign["msgs"]
    t_start, origin, window, b = info["t_start_ns"], info["iteration_origin_s"], info["window_s"], info["frame_bucket"]
    n_rec = keep.playouts[1][2].shape[0]
    assert window == np.ceil(n_rec / FS + 2.0) and origin == np.ceil(16.0 + 2.0)
    accepted = [p for p in keep.playouts if p[0] in ("initial", "iteration")]
    frames = msgs["/campaign/response_frames"]
    per = 2 * -(-n_rec // b)
    assert len(frames) == per * len(accepted)
    for j, (_, k, _, y) in enumerate(accepted):
        chunk = frames[j * per:(j + 1) * per]
        assert {m.iteration for _, m in chunk} == {k}
        pos, values = envelope(f32(y), b)
        np.testing.assert_array_equal(np.array([m.values for _, m in chunk]), values)
        expect = t_start + int((origin + k * window) * 1e9) + np.round(pos * 1e9 / FS).astype(np.int64)
        stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in chunk])
        np.testing.assert_array_equal(stamps, expect)
        np.testing.assert_array_equal(np.array([lt for lt, _ in chunk]), expect)   # log time = stamp
    tf = msgs["/campaign/target_frames"]                  # once per iteration window
    assert len(tf) == per * len(accepted)
    lead = (n_rec - target.shape[0]) // 2
    ext = np.zeros((n_rec, 3))
    ext[lead:lead + target.shape[0]] = target
    np.testing.assert_array_equal(np.array([m.values for _, m in tf[:per]]), envelope(f32(ext), b)[1])
    est = [p for p in keep.playouts if p[0] == "estimating"]
    assert len(msgs["/campaign/estimating/response_frames"]) == per * len(est)
    idf = msgs["/campaign/identification/drive_frames"]
    np.testing.assert_array_equal(np.array([m.values for _, m in idf]), envelope(f32(keep.playouts[0][2]), b)[1])
    for lt, m in msgs["/campaign/iteration_report"]:      # the convergence: at the start of its window
        assert lt == t_start + int((origin + m.iteration * window) * 1e9)


def test_float64_precision_keeps_every_bit_and_full_errors(tmp_path):
    from ilc_drivefile.core.campaign import run_campaign
    from rig_sim.core.published import benign_linear_rig
    rig, target = benign_linear_rig(), road_like_target(2.0)
    rec = recorder(tmp_path / "c.mcap", rig, target, precision="float64", full_error=True)
    keep = Keep()
    run_campaign(rig, target, small_config(method="classical", max_iterations=1), FanOut(rec, keep))
    rec.close()
    msgs = read_all(tmp_path / "c.mcap")
    for (_, _, u, y), (_, d), (_, r) in zip(keep.playouts, msgs["/campaign/drive"], msgs["/campaign/response"]):
        np.testing.assert_array_equal(array_of(d), u)
        np.testing.assert_array_equal(array_of(r), y)
    errors = {m.id: m for _, m in msgs["/campaign/error"]}
    (_, _, u, y) = keep.playouts[1]
    lead = (u.shape[0] - target.shape[0]) // 2
    ext = np.zeros_like(y)
    ext[lead:lead + target.shape[0]] = target
    did = msgs["/campaign/drive"][1][1].id
    np.testing.assert_array_equal(array_of(errors[did + "/error"]), ext - y)
    assert len(errors) == len(keep.playouts) - 1          # not for the identification
    with pytest.raises(ValueError, match="precision"):
        recorder(tmp_path / "x.mcap", rig, target, precision="float16")


def test_a_rejected_step_goes_to_the_rejected_topics(tmp_path):
    """The core says 'rejected' in playout_done (and then playout_rejected): its frames go on
    the rejected topics, the accepted one on the main topics, and an event says so."""
    from ilc_drivefile.core.campaign import IterationRecord, Playout
    from rig_sim.core.published import benign_linear_rig
    rig, target = benign_linear_rig(), road_like_target(2.0)
    rec = recorder(tmp_path / "r.mcap", rig, target)
    n = target.shape[0] + 2 * 256
    rng = np.random.default_rng(0)
    played = []
    for purpose, k in [("initial", 0), ("estimating", 1), ("rejected", 1), ("iteration", 1)]:
        u, y = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
        rec.playout_started("iteration" if purpose == "rejected" else purpose, k, u)
        p = Playout(purpose, k, u, y, 0.01)
        rec.playout_done(p)
        played.append(u)
        if purpose == "rejected":
            rec.playout_rejected(p)
        if purpose in ("initial", "iteration"):
            rec.iteration_done(IterationRecord(k, np.ones(3), 0.5, True, {"initial": 1}, u, y), False)
    rec.close()
    msgs = read_all(tmp_path / "r.mcap")
    assert [(m.purpose, m.iteration) for _, m in msgs["/campaign/drive"]] == [(2, 0), (3, 1), (5, 1), (4, 1)]
    assert {m.drive_id for _, m in msgs["/campaign/rejected/drive_frames"]} == {"cafe0001-0003-rejected"}
    assert {m.iteration for _, m in msgs["/campaign/drive_frames"]} == {0, 1}
    events = [json.loads(m.data) for _, m in msgs["/campaign/events"]]
    rej = [e for e in events if e["event"] == "rejected"]
    assert len(rej) == 1 and rej[0]["seq"] == 3 and rej[0]["recorded_as"] == "rejected"
    reports = [m for _, m in msgs["/campaign/iteration_report"]]
    assert reports[-1].drive_id == "cafe0001-0004-iteration"


def test_ros_side_status_and_interlock(tmp_path):
    from rig_msgs.msg import Channel, PlayoutResult, RigStatus, TimeHistory
    from rig_sim.core.published import benign_linear_rig
    rig = benign_linear_rig()
    rec = recorder(tmp_path / "s.mcap", rig, road_like_target(2.0))
    rec.log_rig_status(RigStatus(rig_name="linear", state=RigStatus.STATE_IDLE))
    full = TimeHistory(id="x-0001-initial", channels=[Channel(name="a", unit="N", samples=[1.0, 2.0])])
    rec.log_playout_result(full, PlayoutResult(drive_id="x-0001-initial", result=PlayoutResult.RESULT_COMPLETED,
                                               response=full))
    rec.log_playout_result(full, PlayoutResult(drive_id="x-0002-iteration", result=PlayoutResult.RESULT_TRIPPED,
                                               channel="Fz_vert", reason="|y| 7e4 above limit 6e4", response=full))
    for _ in range(2):   # the same trip twice: one event
        rec.log_rig_status(RigStatus(rig_name="linear", state=RigStatus.STATE_TRIPPED, channel="Fz_vert",
                                     reason="limit", drive_id="x-0002-iteration"))
    rec.close()
    msgs = read_all(tmp_path / "s.mcap")
    assert [m.state for _, m in msgs["/rig/status"]] == [0, 2, 2]
    (_, ok), (_, trip) = msgs["/rig/playout_result"]
    assert ok.result == 0 and [list(c.samples) for c in ok.response.channels] == [[]]   # on /campaign/response
    assert [c.name for c in ok.response.channels] == ["a"]
    assert trip.result == 1 and trip.channel == "Fz_vert" and list(trip.response.channels[0].samples) == [1.0, 2.0]
    assert [list(c.samples) for _, m in msgs["/rig/drive"] for c in m.channels] == [[], [1.0, 2.0]]
    events = [json.loads(m.data) for _, m in msgs["/campaign/events"]]
    trips = [e for e in events if e["event"] == "interlock"]
    assert [e["source"] for e in trips] == ["rig/playout_result", "rig/status"]
    assert trips[0]["reason"].startswith("|y| 7e4") and trips[0]["result"] == "tripped"


def test_the_file_is_complete_between_playouts(tmp_path):
    """After each playout the file ends with a summary and footer: make_reader opens it mid-campaign."""
    from mcap.reader import make_reader
    from ilc_drivefile.core.campaign import run_campaign
    from rig_sim.core.published import benign_linear_rig
    rig, target = benign_linear_rig(), road_like_target(2.0)
    path = tmp_path / "live.mcap"
    rec = recorder(path, rig, target)
    seen = []

    class Peek:
        def __getattr__(self, name):
            return lambda *a: None

        def playout_done(self, p):
            assert rec.drain(timeout=60)
            with open(path, "rb") as fh:
                drives = [m for _, ch, m in make_reader(fh).iter_messages(topics=["/campaign/drive"])]
            seen.append(len(drives))

    run_campaign(rig, target, small_config(method="classical", max_iterations=2), FanOut(rec, Peek()))
    rec.close()
    assert seen == [1, 2, 3, 4]


def test_a_failing_disk_never_stops_the_campaign(tmp_path, monkeypatch):
    from ilc_drivefile.core.campaign import run_campaign
    from ilc_drivefile.record import mcapfile
    from rig_sim.core.published import benign_linear_rig
    rig, target = benign_linear_rig(), road_like_target(2.0)
    rec = recorder(tmp_path / "full.mcap", rig, target)
    assert rec.drain(timeout=60)

    def full(self, entries):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(mcapfile.McapFile, "write_chunk", full)
    result = run_campaign(rig, target, small_config(method="classical", max_iterations=2), rec)
    info = rec.close(result)
    assert not result.failed and len(result.iterations) == 3
    assert "No space left on device" in info["error"] and str(tmp_path / "full.mcap") in info["error"]
    assert rec.error is not None


def test_drain_answers_at_once_after_the_file_failed(tmp_path, monkeypatch):
    """A failed file drops later jobs but never the barrier a checkpoint waits on (a full disk
    once made every checkpoint wait the whole drain timeout)."""
    import time
    from ilc_drivefile.record import mcapfile
    from ilc_drivefile.record.worker import RecordWorker
    worker = RecordWorker(tmp_path / "w.mcap", library="test")

    def full(self, entries):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(mcapfile.McapFile, "write_chunk", full)
    worker.submit(lambda w: w.file.write_chunk([]))
    t0 = time.monotonic()
    assert worker.drain(timeout=30.0) and worker.drain(timeout=30.0)
    assert time.monotonic() - t0 < 5.0
    assert worker.error is not None and "No space left" in str(worker.error)
    worker.close()


def test_a_record_that_cannot_be_created_is_one_output_error(tmp_path):
    from ilc_drivefile.core.atomic import OutputError
    from rig_sim.core.published import benign_linear_rig
    (tmp_path / "f").write_text("a file")
    with pytest.raises(OutputError, match="f/campaign.mcap"):
        recorder(tmp_path / "f" / "campaign.mcap", benign_linear_rig(), road_like_target(2.0))


# -- the Foxglove layout --------------------------------------------------------------------------
def test_layout_file_matches_the_generator_and_uses_foxglove_keys():
    from ilc_drivefile.layout import TITLE_KEY, foxglove_layout
    from ilc_drivefile.record.topics import TOPICS
    layout = json.loads((REPO / "foxglove" / "campaign_layout.json").read_text())
    assert layout == foxglove_layout(["Fx_long", "Fy_lat", "Fz_vert"], ["Fx_cmd", "Fy_cmd", "Z_cmd"], 1.0)
    for pid, cfg in layout["configById"].items():
        assert "title" not in cfg and cfg[TITLE_KEY]
        for p in cfg.get("paths", []):
            topic = p["value"].split(".")[0]
            assert topic in TOPICS or float(p["value"]) == 1.0, p["value"]
    conv = layout["configById"]["Plot!convergence"]
    assert conv["xAxisVal"] == "custom" and conv["xAxisPath"] == {"value": "/campaign/iteration_report.iteration",
                                                                   "enabled": True}
    assert layout["configById"]["Plot!tvr0"]["xAxisVal"] == "timestamp"


def test_layout_of_many_channels_keeps_six_time_panels(tmp_path):
    from ilc_drivefile.layout import foxglove_layout, write_layout
    names = [f"ch{i}" for i in range(24)]
    cfg = foxglove_layout(names)["configById"]
    tvr = [k for k in cfg if k.startswith("Plot!tvr")]
    assert len(tvr) == 6
    plotted = {p["value"] for k in tvr for p in cfg[k]["paths"]}
    assert plotted == {f"/campaign/{s}_frames.values[{i}]" for s in ("target", "response") for i in range(24)}
    write_layout(tmp_path / "l.json", names)
    assert json.loads((tmp_path / "l.json").read_text())["configById"] == cfg
    assert [p.name for p in tmp_path.iterdir()] == ["l.json"]      # atomic: no temporary file left
