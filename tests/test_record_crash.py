"""A writer process killed with SIGKILL: what it leaves, and ``recover`` making it a complete MCAP
that ``mcap.reader.make_reader`` opens."""
from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import REPO, road_like_target

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)

pytest.importorskip("rig_msgs.msg")

CHILD = textwrap.dedent("""
    import os, signal, sys, time
    sys.path[:0] = {paths!r}
    from conftest import road_like_target
    from rig_sim.core.published import benign_linear_rig
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from ilc_drivefile.record import mcapfile
    from ilc_drivefile.record.writer import CampaignRecorder

    KILL_AT_CHUNK = {kill_at}    # > 0: kill this process in the middle of writing that chunk

    if KILL_AT_CHUNK:
        original = mcapfile.McapFile.write_chunk
        calls = [0]

        def write_chunk(self, entries):
            calls[0] += 1
            if calls[0] == KILL_AT_CHUNK:
                first = entries[0]
                buffers = iter(first.buffers)

                def torn():
                    yield next(buffers)
                    self._fh.flush()
                    os.kill(os.getpid(), signal.SIGKILL)
                first.buffers = torn()
            return original(self, entries)
        mcapfile.McapFile.write_chunk = write_chunk

    class SlowRig:
        def __init__(self):
            self.rig = benign_linear_rig()
            self.sample_rate = self.rig.sample_rate
            self.drive_limits = self.rig.drive_limits
            self.drive_channels = self.rig.drive_channels
        def play(self, drive):
            time.sleep(0.25 if not KILL_AT_CHUNK else 0)
            return self.rig.play(drive)

    rig = SlowRig()
    target = road_like_target(4.0)
    lg = CampaignRecorder({path!r}, campaign_id="kill", channel_names=rig.rig.response_channels,
                          units=rig.rig.response_units, drive_channels=rig.drive_channels,
                          drive_units=rig.rig.drive_units, sample_rate=rig.sample_rate, target=target,
                          parameters={{}}, start_time_ns=1_700_000_000 * 10**9)

    class Announce:
        def __getattr__(self, name):
            return lambda *a: None
        def playout_done(self, p):
            lg.drain()                   # what is announced is on disk
            print("PLAYOUT", p.purpose, p.iteration, flush=True)

    class Fan:
        def __init__(self, *o): self.o = o
        def __getattr__(self, n): return lambda *a: [getattr(x, n)(*a) for x in self.o]

    cfg = CampaignConfig(method="classical", identification_s=16.0, nfft=256, max_iterations=30,
                         tolerance_pct=1e-6)
    run_campaign(rig, target, cfg, Fan(lg, Announce()))
    lg.close()
    print("FINISHED", flush=True)
""")
PATHS = [str(REPO / "tests"), str(REPO / "ros2_ws/src/ilc_drivefile"), str(REPO / "ros2_ws/src/rig_sim")]


def _child(path, kill_at=0):
    return subprocess.Popen([sys.executable, "-c", CHILD.format(paths=PATHS, path=str(path), kill_at=kill_at)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _read_drives(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        return [m.decoded_message for m in reader.iter_decoded_messages(topics=["/campaign/drive"])]


def _same_campaign(n_iterations):
    """The same campaign in process (the rig and the noise are seeded): its playouts."""
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from rig_sim.core.published import benign_linear_rig
    drives = []

    class Keep:
        def __getattr__(self, name):
            return lambda *a: None

        def playout_done(self, p):
            drives.append(p.drive.copy())

    cfg = CampaignConfig(method="classical", identification_s=16.0, nfft=256, max_iterations=n_iterations,
                         tolerance_pct=1e-6)
    run_campaign(benign_linear_rig(), road_like_target(4.0), cfg, Keep())
    return drives


def test_sigkill_during_a_playout_leaves_a_complete_file(tmp_path):
    """Killed from outside while the rig plays: every announced playout is in the file, and the
    file is complete (it ended with its summary at the last checkpoint): make_reader opens it."""
    from ilc_drivefile.record.recover import is_complete
    path = tmp_path / "killed.mcap"
    child = _child(path)
    seen = []
    try:
        while len(seen) < 4:
            line = child.stdout.readline()
            if not line:
                break
            if line.startswith("PLAYOUT"):
                seen.append(line.split()[1:])
        assert len(seen) >= 4, f"child did not get going: {child.stderr.read() if child.poll() is not None else ''}"
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    if not is_complete(path):   # killed while a checkpoint was being written (rare): recover first
        from ilc_drivefile.record.recover import recover
        recover(path)
    drives = _read_drives(path)
    assert len(drives) >= len(seen) >= 4
    for d, u in zip(drives, _same_campaign(len(drives))):
        np.testing.assert_array_equal(np.stack([c.samples for c in d.channels], 1),
                                      u.astype(np.float32).astype(np.float64))


@pytest.fixture(scope="module")
def torn(tmp_path_factory):
    """A record whose writer was SIGKILLed in the middle of a chunk (the drive of playout 5)."""
    path = tmp_path_factory.mktemp("torn") / "campaign.mcap"
    # chunks: 1 at the start; per playout frames, drive, response, event; 1 after the FRF and each
    # report: identification, FRF, k=0, report, k=1, report, k=2, report, then k=3's frames and drive
    child = _child(path, kill_at=1 + 4 + 1 + 4 + 1 + 4 + 1 + 4 + 1 + 2)
    out, err = child.communicate(timeout=120)
    assert child.returncode == -signal.SIGKILL, err
    assert "FINISHED" not in out
    return path


def test_a_torn_record_is_read_up_to_its_last_complete_chunk(torn):
    from mcap.reader import NonSeekingReader, make_reader
    from ilc_drivefile.record.reader import Status, iter_messages
    with open(torn, "rb") as fh, pytest.raises(Exception):
        make_reader(fh).get_summary()                 # no footer: the indexed reader cannot open it
    count = 0
    with open(torn, "rb") as fh:
        try:
            for _ in NonSeekingReader(fh, validate_crcs=True).iter_messages(log_time_order=False):
                count += 1
        except Exception:
            pass                                       # the torn tail
    st = Status()
    ours = list(iter_messages(torn, None, st))
    assert st.truncated and "incomplete record" in st.error and len(ours) == count > 0


def test_recover_makes_a_file_make_reader_opens(torn, tmp_path):
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory
    from ilc_drivefile.record.reader import Status, iter_messages
    from ilc_drivefile.record.recover import recover
    path = tmp_path / "campaign.mcap"
    shutil.copy(torn, path)
    before = [(t, lt, d) for t, lt, d in iter_messages(path, None, Status())]
    rec = recover(path)
    assert (tmp_path / "campaign.mcap.truncated").read_bytes() == torn.read_bytes()     # the original kept
    assert rec.messages == len(before) and rec.bytes_dropped > 0 and rec.last_playout["seq"] == 4
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        after = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]
        assert summary.statistics.message_count == len(before) == len(after)
        drives = [d.decoded_message for d in reader.iter_decoded_messages(topics=["/campaign/drive"])]
    assert sorted(after) == sorted(before)
    with open(path, "rb") as fh:
        assert sum(1 for _ in NonSeekingReader(fh, validate_crcs=True).iter_messages()) == len(before)
    assert [d.purpose for d in drives] == [1, 2, 4, 4]     # the 5th playout was being written
    for d, u in zip(drives, _same_campaign(3)):
        np.testing.assert_array_equal(np.stack([c.samples for c in d.channels], 1),
                                      u.astype(np.float32).astype(np.float64))
    assert all(c.metadata["offered_qos_profiles"].startswith("- history:") for c in summary.channels.values())
    from ilc_drivefile.record.reader import RecordError
    with pytest.raises(RecordError, match="nothing to recover"):
        recover(path)
