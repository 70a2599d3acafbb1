"""iterate in its own process, as the process tests start it."""
from __future__ import annotations

import subprocess
import threading
import time
from pathlib import Path

from conftest import env as _env, executable


def iterate(domain: int, tmp: Path, *params: str, netns: str = "", timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [executable("ilc_drivefile", "iterate"), "--ros-args",
           *[a for p in ("identification_s:=32.0", f"output_dir:={tmp}", "rig_timeout_s:=15.0", *params)
             for a in ("-p", p)]]
    if netns:
        cmd = ["ip", "netns", "exec", netns, *cmd]
    return subprocess.run(cmd, env=_env(domain), capture_output=True, text=True, timeout=timeout)


def error_lines(out: subprocess.CompletedProcess) -> list[str]:
    assert "Traceback" not in out.stdout + out.stderr, out.stdout + out.stderr
    return [ln for ln in out.stderr.splitlines() if ln.startswith("iterate: error:")]


class Iterate:
    """iterate in its own process, its output lines collected as they come."""

    def __init__(self, domain: int, *params: str, debug: bool = False) -> None:
        cmd = [executable("ilc_drivefile", "iterate"), "--ros-args", *[a for p in params for a in ("-p", p)]]
        if debug:                                # the rig client's "drive ... sent" lines
            cmd += ["--log-level", "ilc_drivefile:=debug"]
        self.proc = subprocess.Popen(cmd, env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [threading.Thread(target=lambda: self.out.extend(self.proc.stdout), daemon=True),
                         threading.Thread(target=lambda: self.err.extend(self.proc.stderr), daemon=True)]
        for t in self._threads:
            t.start()

    def wait_for(self, text: str, timeout: float = 120) -> None:
        deadline = time.monotonic() + timeout
        while not any(text in ln for ln in self.out) and time.monotonic() < deadline:
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        assert any(text in ln for ln in self.out), "".join(self.out + self.err)

    def finish(self, timeout: float = 120) -> int:
        code = self.proc.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=5)
        return code
