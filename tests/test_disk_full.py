"""A full disk at any point of a run: either a complete run (summary.json present, every output it
lists valid) or a clearly incomplete one (no summary.json) whose finished files are valid; one
line on stderr, exit 4, no temporary files left, the last accepted drive written first."""
from __future__ import annotations

import errno
import io
import json
import os
import subprocess
from pathlib import Path

import pytest
from rclpy.parameter import Parameter

from helpers.inprocess import ModelRig


def _iterate(ros, out_dir: Path) -> tuple[int, str, str]:
    from ilc_drivefile.iterate import run_iterate
    from ilc_drivefile.node import IlcNode
    ilc = ros.add(IlcNode(context=ros.context, node_name=f"ilc_{abs(hash(out_dir)) % 10**8}", parameter_overrides=[Parameter("report_every_iteration", value=False),
        Parameter("output_dir", value=str(out_dir)), Parameter("identification_s", value=32.0),
        Parameter("nfft", value=256), Parameter("method", value="classical"), Parameter("max_iterations", value=2),
        Parameter("tolerance_pct", value=1e-4), Parameter("save_iteration_drives", value=True),
        Parameter("target_band_filter", value=True)]))   # below the default target's out-of-band floor
    ilc.rig = ModelRig("linear", name="inprocess")
    out, err = io.StringIO(), io.StringIO()
    code = run_iterate(ilc, out, err=err)
    return code, out.getvalue(), err.getvalue()


def _valid(path: Path) -> None:
    """Every finished file of a run reads back."""
    from ilc_drivefile.core.files import read_time_history
    from ilc_drivefile.record.reader import scan
    if path.suffix in (".drv", ".csv", ".rsp"):
        read_time_history(path)
    elif path.suffix == ".json":
        json.loads(path.read_text())
    elif path.suffix == ".mcap":
        scan(path)
    elif path.suffix == ".png":
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
    elif path.suffix == ".npz":
        import numpy as np
        with np.load(path, allow_pickle=False) as z:
            assert z.files


def _check_run(root: Path, code: int, out: str, err: str) -> str:
    assert "Traceback" not in out + err
    runs = [p for p in root.iterdir() if p.is_dir() and not p.is_symlink()] if root.exists() else []
    if code == 0 or code == 1:
        (run,) = runs
        summary = json.loads((run / "summary.json").read_text())
        for name in summary["outputs"]:
            _valid(run / name)
        return "complete"
    assert code == 4, (code, out, err)
    lines = [ln for ln in err.splitlines() if ln.startswith("iterate: error:")]
    assert len(lines) == 1 and ("No space left" in lines[0] or "output" in lines[0]), err
    for run in runs:
        assert not (run / "summary.json").exists()
        for p in run.iterdir():
            assert not p.name.endswith(".tmp"), f"temporary file left: {p}"
            _valid(p)
        if "drive_final" in lines[0]:   # the final drive failed: the checkpoint and the iterations' drives keep it
            assert (run / "checkpoint.npz").exists() and any(p.name.startswith("drive_k") for p in run.iterdir())
    return "incomplete"


def _bytes(size: str) -> int:
    """``64k``/``1m`` as bytes (tmpfs's size option)."""
    return int(size[:-1]) * {"k": 1024, "m": 1024 ** 2}[size[-1]]


def _tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True).returncode == 0


@pytest.mark.slow
@pytest.mark.parametrize("size", ["64k", "1m", "3m", "16m"])
def test_a_full_tmpfs_leaves_a_complete_or_a_clearly_incomplete_run(ros, tmp_path, size):
    mnt = tmp_path / "disk"
    if not _tmpfs(mnt, size):
        pytest.skip("needs root and mount -t tmpfs (the simulated ENOSPC test below runs instead)")
    try:
        code, out, err = _iterate(ros, mnt / "runs")
        kind = _check_run(mnt / "runs", code, out, err)
        written = sum(f.stat().st_size for f in (mnt / "runs").rglob("*") if f.is_file())
        if size == "16m":            # a whole run is about 1-2 MB: it fits
            assert kind == "complete", (kind, written)
        elif size == "64k":          # the record and the identification's FRF alone do not
            assert kind == "incomplete", (kind, written)
        else:                        # either, but a complete run is one that fit
            assert kind == "incomplete" or written <= _bytes(size), (kind, written)
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


@pytest.mark.slow
@pytest.mark.parametrize("fail_at", [1, 3, 8, 1000])
def test_a_simulated_enospc_at_the_nth_write(ros, tmp_path, monkeypatch, fail_at):
    """Every atomic write (drives, checkpoints, figures, summary) after the first ``fail_at``-1
    raises ENOSPC, as a full disk does."""
    from ilc_drivefile.core import atomic
    real = atomic.atomic_open
    count = {"n": 0}

    def failing(path):
        count["n"] += 1
        if count["n"] >= fail_at:
            raise atomic.OutputError(path, os.strerror(errno.ENOSPC), errno.ENOSPC)
        return real(path)

    monkeypatch.setattr(atomic, "atomic_open", failing)
    code, out, err = _iterate(ros, tmp_path / "runs")
    kind = _check_run(tmp_path / "runs", code, out, err)
    assert kind == ("complete" if fail_at == 1000 else "incomplete")
