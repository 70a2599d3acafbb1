"""A resumed campaign continues its record: a record cut short is recovered, the file goes on
where its data ends, and the resumed playouts land in the windows of their iterations."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import road_like_target

pytest.importorskip("rig_msgs.msg")

FS = 256.0
T_START = 1_700_000_000 * 10**9


def _recorder(path, target, **kw):
    from ilc_drivefile.record.writer import CampaignRecorder
    return CampaignRecorder(path, campaign_id="res", channel_names=["a", "b", "c"], units=["N"] * 3,
                            drive_channels=["u", "v", "w"], drive_units=["N"] * 3, sample_rate=FS, target=target,
                            parameters={"method": "classical"}, tolerance_pct=1.0, **{"start_time_ns": T_START, **kw})


def _play(rec, purpose, k, n, rng):
    from ilc_drivefile.core.campaign import IterationRecord, Playout
    u, y = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    rec.playout_started(purpose, k, u)
    rec.playout_done(Playout(purpose, k, u, y, 0.0))
    if purpose != "identification":
        rec.iteration_done(IterationRecord(k, np.ones(3), 0.5, True, {"initial": 1}), False)
    return u


@pytest.mark.parametrize("torn", [False, True], ids=["complete", "cut-short"])
def test_a_resumed_campaign_continues_its_record(tmp_path, torn):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    target = road_like_target(2.0)
    n = target.shape[0] + 2 * 256
    rng = np.random.default_rng(0)
    path = tmp_path / "campaign.mcap"
    rec = _recorder(path, target)
    _play(rec, "identification", -1, 16 * 256, rng)
    for k in range(3):
        _play(rec, "initial" if k == 0 else "iteration", k, n, rng)
    assert rec.drain(timeout=60)
    if torn:   # killed while writing the next playout: the summary dropped, a torn chunk begun
        from ilc_drivefile.record.mcapfile import read_state
        data_end = read_state(str(path))[1]
        rec.playout_started("iteration", 3, np.zeros((n, 3)))
        data = path.read_bytes()[:data_end]
        rec.close()
        path.write_bytes(data + b"\x06" + b"\x00" * 8 + b"torn chunk")
    else:
        rec.close()
    rec2 = _recorder(path, target, start_time_ns=T_START + 10**12)   # continued by default; its t_start wins
    _play(rec2, "iteration", 3, n, rng)
    _play(rec2, "iteration", 4, n, rng)
    info = rec2.close()
    assert (tmp_path / "campaign.mcap.truncated").exists() == torn
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        msgs = {}
        for _, ch, m, d in reader.iter_decoded_messages():
            msgs.setdefault(ch.topic, []).append((m.log_time, d))
    drives = msgs["/campaign/drive"]
    assert [(d.iteration, d.id) for _, d in drives] == [
        (-1, "res-0001-identification"), (0, "res-0002-initial"), (1, "res-0003-iteration"),
        (2, "res-0004-iteration"), (3, "res-0005-iteration"), (4, "res-0006-iteration")]
    origin, window = 18.0, np.ceil(n / FS + 2.0)
    for lt, d in drives[1:]:                            # every iteration in its own window, resumed or not
        assert lt == T_START + int((origin + d.iteration * window) * 1e9)
    assert len(msgs["/campaign/target"]) == 1 and len(msgs["/campaign/parameters"]) == 1
    per = len(msgs["/campaign/response_frames"]) // 5
    assert len(msgs["/campaign/target_frames"]) == 5 * per           # once in each of the five windows
    events = [json.loads(d.data) for _, d in msgs["/campaign/events"]]
    resumed = [e for e in events if e["event"] == "resumed"]
    assert len(resumed) == 1 and resumed[0]["playouts_recorded"] == 4
    assert info["messages"]["/campaign/drive"] == 6     # the counts cover the whole record
    reports = [d for _, d in msgs["/campaign/iteration_report"]]
    assert [r.iteration for r in reports] == [0, 1, 2, 3, 4]


def test_resume_without_a_record_starts_one_and_false_overwrites(tmp_path):
    rec = _recorder(tmp_path / "campaign.mcap", road_like_target(2.0), resume=True)
    _play(rec, "initial", 0, 1024, np.random.default_rng(1))
    assert rec.close()["messages"]["/campaign/parameters"] == 1
    again = _recorder(tmp_path / "campaign.mcap", road_like_target(2.0), resume=False)
    assert "/campaign/drive" not in again.close()["messages"]


def test_resume_of_a_file_that_is_not_a_record_is_one_output_error(tmp_path):
    from ilc_drivefile.core.atomic import OutputError
    (tmp_path / "campaign.mcap").write_bytes(b"garbage, not an mcap")
    with pytest.raises(OutputError, match="cannot continue the record"):
        _recorder(tmp_path / "campaign.mcap", road_like_target(2.0), resume=True)
