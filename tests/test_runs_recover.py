"""``runs recover`` through the executable: it works on the file it is given, refuses what is not
an MCAP record or holds nothing to recover (exit 2, the file untouched), respects a run's lock, and
makes records written by the ``mcap`` library itself -- channels and schemas defined inside a torn
chunk, messages outside chunks, attachments -- complete files that ``make_reader`` opens."""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import executable

pytestmark = pytest.mark.slow      # process tests (scripts/test --fast leaves them out)

pytest.importorskip("mcap")
MAGIC = b"\x89MCAP0\r\n"


def runs(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([executable("ilc_drivefile", "runs"), *argv], capture_output=True, text=True, timeout=120)


def one_line_error(out: subprocess.CompletedProcess, *needles: str) -> str:
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stdout == "" and len(out.stderr.splitlines()) == 1 and out.stderr.startswith("runs: error: "), out.stderr
    for n in needles:
        assert n in out.stderr, out.stderr
    return out.stderr


def third_party_mcap(path: Path, *, chunked: bool = True, seed: int = 3) -> list[tuple[str, int, bytes]]:
    """A record written by the mcap library: channels and schemas registered as it goes (inside the
    chunks when chunked), an attachment and metadata; returns (topic, log time, data) per message."""
    from mcap.writer import CompressionType, Writer
    rng = np.random.default_rng(seed)
    written = []
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=16 * 1024, compression=CompressionType.ZSTD, use_chunking=chunked)
        w.start(profile="", library="someone else's logger")
        channels = []
        for i in range(60):
            if i % 12 == 0:      # a new schema and channel every so often, after chunks were written
                sid = w.register_schema(name=f"demo/Thing{i}", encoding="jsonschema", data=b"{}")
                channels.append((w.register_channel(topic=f"/thing/{i}", message_encoding="json", schema_id=sid),
                                 f"/thing/{i}"))
            for cid, topic in channels:
                data = rng.bytes(int(rng.integers(200, 900)))
                t = 1_000_000_000 + i * 10_000_000 + cid
                w.add_message(channel_id=cid, log_time=t, publish_time=t, data=data)
                written.append((topic, t, data))
            if i == 20:
                w.add_attachment(create_time=1, log_time=2, name="calibration.txt", media_type="text/plain",
                                 data=b"gain 1.0\n")
                w.add_metadata("rig", {"name": "bench 3"})
        w.finish()
    return written


def read_all(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        got = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]
        assert summary.statistics.message_count == len(got)
    return got


@pytest.mark.parametrize("chunked", [True, False], ids=["chunked", "unchunked"])
def test_a_torn_third_party_record_becomes_one_make_reader_opens(tmp_path, chunked):
    from mcap.reader import make_reader
    whole = tmp_path / "whole.mcap"
    written = third_party_mcap(whole, chunked=chunked)
    data = whole.read_bytes()
    torn = tmp_path / "theirs.mcap"
    torn.write_bytes(data[:int(len(data) * 0.7)])        # cut at 70 %, inside a chunk (or a message)
    original = torn.read_bytes()
    with open(torn, "rb") as fh, pytest.raises(Exception):
        make_reader(fh).get_summary()
    out = runs("recover", str(torn))
    assert out.returncode == 0, out.stdout + out.stderr
    assert (tmp_path / "theirs.mcap.truncated").read_bytes() == original
    got = read_all(torn)
    assert len(got) > len(written) // 2                  # everything up to the tear ...
    assert sorted(got) == sorted(written[:len(got)])      # ... exactly as written, nothing else
    topics = {t for t, _, _ in got}
    assert len(topics) >= 3 and "/thing/24" in topics      # channels defined inside later chunks too
    from mcap.reader import make_reader
    with open(torn, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary.statistics.attachment_count == 1 and summary.statistics.metadata_count == 1
    assert [a.name for a in summary.attachment_indexes] == ["calibration.txt"]


def test_recover_works_on_the_file_it_is_given(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    written = third_party_mcap(run / "campaign.mcap")
    complete = (run / "campaign.mcap").read_bytes()
    (run / "other.mcap").write_bytes(complete[:int(len(complete) * 0.6)])
    out = runs("recover", str(run / "other.mcap"))
    assert out.returncode == 0 and "other.mcap" in out.stdout, out.stdout + out.stderr
    assert (run / "campaign.mcap").read_bytes() == complete                  # not the run's record
    assert not (run / "campaign.mcap.truncated").exists() and (run / "other.mcap.truncated").exists()
    got = read_all(run / "other.mcap")
    assert 0 < len(got) < len(written)


@pytest.mark.parametrize("content,needle", [
    (MAGIC + np.random.default_rng(5).bytes(50_000), "not an MCAP record"),
    (MAGIC, "not an MCAP record"),
    (b"PK\x03\x04" + bytes(200), "not an MCAP file"),
])
def test_what_is_not_a_record_is_refused_and_left_untouched(tmp_path, content, needle):
    path = tmp_path / "campaign.mcap"
    path.write_bytes(content)
    one_line_error(runs("recover", str(tmp_path)), needle)
    assert path.read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == ["campaign.mcap"]   # no .truncated, no temporary


def test_a_record_with_nothing_to_recover_is_refused(tmp_path):
    whole = tmp_path / "whole.mcap"
    third_party_mcap(whole)
    data = whole.read_bytes()
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:300])                           # the header and the start of the first chunk
    one_line_error(runs("recover", str(head)), "nothing to recover")
    assert head.read_bytes() == data[:300] and not (tmp_path / "head.mcap.truncated").exists()


def test_recover_takes_the_run_directory_s_lock(tmp_path):
    from ilc_drivefile.runlock import RunLock
    run = tmp_path / "run"
    run.mkdir()
    third_party_mcap(run / "whole.mcap")
    data = (run / "whole.mcap").read_bytes()
    (run / "campaign.mcap").write_bytes(data[:len(data) // 2])
    (run / "checkpoint.npz").write_bytes(b"")            # a run directory
    lock = RunLock.acquire(run)
    try:
        one_line_error(runs("recover", str(run)), f"pid {os.getpid()} on host {socket.gethostname()}")
        assert (run / "campaign.mcap").read_bytes() == data[:len(data) // 2]
    finally:
        lock.release()
    assert runs("recover", str(run)).returncode == 0


def test_a_symlinked_record_is_refused(tmp_path):
    elsewhere = tmp_path / "elsewhere.mcap"
    third_party_mcap(elsewhere)
    data = elsewhere.read_bytes()
    elsewhere.write_bytes(data[:len(data) // 2])
    run = tmp_path / "run"
    run.mkdir()
    os.symlink(elsewhere, run / "campaign.mcap")
    one_line_error(runs("recover", str(run)), "symbolic link")
    assert elsewhere.read_bytes() == data[:len(data) // 2]
