"""Shared fixtures. ROS tests get their own rclpy Context and ROS_DOMAIN_ID each, and tear
everything down in ``finally`` (endpoints left alive between tests have crashed Fast DDS)."""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
for pkg in ("ilc_drivefile", "rig_sim"):  # the cores also import from the source tree
    src = str(REPO / "ros2_ws" / "src" / pkg)
    if src not in sys.path:
        sys.path.append(src)

_DOMAIN_BASE = int(os.environ.get("ILC_TEST_DOMAIN_BASE", str(10 + os.getpid() % 150)))
_domains = itertools.count()


def next_domain_id() -> int:
    """A domain id no other test of this run uses (0..232 are valid with Fast DDS defaults)."""
    return (_DOMAIN_BASE + next(_domains)) % 200 + 20


def assert_resumes_as_uninterrupted(make_rig, target, paths, whole) -> None:
    """Every checkpoint in ``paths``, resumed on a fresh ``make_rig()``, ends as ``whole`` (the
    uninterrupted campaign's result): the same iterations, errors and playout counts."""
    from ilc_drivefile.core.campaign import load_state, run_campaign
    for path in paths:
        state, config, _ = load_state(path)
        resumed = run_campaign(make_rig(), target, config, state=state)
        assert [r.iteration for r in resumed.iterations] == [r.iteration for r in whole.iterations]
        for a, b in zip(resumed.iterations, whole.iterations):
            np.testing.assert_allclose(a.rms_error_pct, b.rms_error_pct, rtol=1e-9)
        assert resumed.playouts == whole.playouts, path.name


class Checkpoints:
    """Saves the state after every playout to its own file, as a run directory would."""

    def __init__(self, directory, config):
        self.directory = directory
        self.config = config
        self.paths = []

    def checkpoint(self, state: CampaignState) -> None:
        path = self.directory / f"state{len(self.paths):02d}.npz"
        from ilc_drivefile.core.campaign import save_state
        save_state(path, state, self.config, extra={"n": len(self.paths)})
        self.paths.append(path)


def playouts_to_tolerance(make_rig, target, configs, tol: float = 1.0, seed: int = 0) -> list:
    """Playouts to ``tol`` % in every channel (None: not reached) of each config, as
    ``scripts/benchmark_convergence`` counts them: one identification on ``make_rig(seed)`` (with
    ``configs[0]``) shared by every config, each campaign on a fresh ``make_rig(seed + 1)``. A
    campaign whose rig fails is an error of the test, not a count."""
    from ilc_drivefile.core.campaign import identify, run_campaign
    est = identify(make_rig(seed), configs[0])
    out = []
    for cfg in configs:
        res = run_campaign(make_rig(seed + 1), target, cfg, estimate=est)
        assert res.failure is None, res.failure
        out.append(next((r.playouts_total for r in res.iterations if r.max_rms_error_pct < tol), None))
    return out


def road_like_target(seconds: float = 12.0, fs: float = 256.0, seed: int = 7,
                     scale=(800.0, 800.0, 1500.0)) -> np.ndarray:
    """A band-limited (0.5-15 Hz), ramped 3-channel record for tests."""
    from ilc_drivefile.core.signals import band_limited_noise, cosine_taper
    n = int(seconds * fs)
    x = band_limited_noise(n, 3, fs, f_lo=0.5, f_hi=15.0, rng=np.random.default_rng(seed))
    return x * np.asarray(scale)[None, :] * cosine_taper(n, int(fs))[:, None]


class RosHarness:
    """A Context, one executor spinning in a thread, and the nodes added to it."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import MultiThreadedExecutor
        self.domain_id = next_domain_id()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.context)
        self.nodes = []
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.started = False

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # executor shutdown races are known; the test's asserts decide
            pass

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        if not self.started:
            self.thread.start()
            self.started = True
        return node

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=5.0)
        finally:
            for node in reversed(self.nodes):
                try:
                    node.destroy_node()
                except Exception:
                    pass
            self.context.try_shutdown()
            if self.started:
                self.thread.join(timeout=5.0)


@pytest.fixture
def ros():
    harness = RosHarness()
    try:
        yield harness
    finally:
        harness.close()


# -- separate processes over DDS --------------------------------------------------------------
def executable(pkg: str, exe: str) -> str:
    """``<prefix>/lib/<pkg>/<exe>`` found through the ament index (what ``ros2 run`` runs)."""
    from ament_index_python.packages import get_package_prefix
    return os.path.join(get_package_prefix(pkg), "lib", pkg, exe)


def env(domain: int) -> dict[str, str]:
    """The environment of a child process on its own ROS_DOMAIN_ID."""
    out = dict(os.environ)
    out["ROS_DOMAIN_ID"] = str(domain)
    out["PYTHONUNBUFFERED"] = "1"
    return out


def stop_process(proc: subprocess.Popen, reader: threading.Thread, sig: int = signal.SIGINT) -> None:
    """Stop a child process with ``sig`` (killed after 10 s) and let its output reader finish."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    reader.join(timeout=5)


class Rig:
    """rig_sim in its own process (and optionally its own namespace or network namespace)."""

    def __init__(self, domain: int, *params: str, ns: str = "", netns: str = "") -> None:
        cmd = [executable("rig_sim", "rig_sim"), "--ros-args", *[a for p in params for a in ("-p", p)]]
        if ns:
            cmd += ["-r", f"__ns:={ns}"]
        if netns:
            cmd = ["ip", "netns", "exec", netns, *cmd]
        self.proc = subprocess.Popen(cmd, env=env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True)
        self._reader.start()

    def wait_ready(self, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while not any("ready" in ln for ln in self.lines) and time.monotonic() < deadline:
            assert self.proc.poll() is None, "".join(self.lines)
            time.sleep(0.05)

    def stop(self) -> str:
        stop_process(self.proc, self._reader)
        return "".join(self.lines)




#: the project's executables (and what puts a process into a network namespace): a test that starts
#: one is a process test, marked ``slow`` (``scripts/test --fast`` leaves it out)
PROCESS_COMMANDS = ("iterate", "rig_sim", "runs", "ros2run", "demo", "setup", "netns", "node")


@pytest.fixture(autouse=True)
def _process_tests_are_marked_slow(request, monkeypatch):
    """A test not marked ``slow`` that starts one of :data:`PROCESS_COMMANDS` fails naming it,
    so the fast tier stays free of process tests."""
    if request.node.get_closest_marker("slow") is not None:
        yield
        return
    real = subprocess.Popen.__init__

    def guarded(self, args, *rest, **kwargs):
        words = [str(a) for a in (args if isinstance(args, (list, tuple)) else str(args).split())]
        started = [w for w in words if Path(w).name in PROCESS_COMMANDS]
        if started:
            raise AssertionError(f"{request.node.nodeid} starts {started[0]!r}: mark it @pytest.mark.slow")
        real(self, args, *rest, **kwargs)

    monkeypatch.setattr(subprocess.Popen, "__init__", guarded)
    yield
