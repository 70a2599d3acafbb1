"""The benchmarks' stand-in N-channel linear rig and synthetic target (scripts/benchmark_scale*).

A lightweight linear plant of N drive and N response channels, vectorised over channels:

* each response follows its own drive through a second-order low-pass (unity static gain,
  natural frequency spread over 14-30 Hz, damping 0.5): y_i = H_i(z) u_i;
* weak coupling: every response also sees ``coupling`` x a first-order low-pass (8 Hz) of a
  fixed random mix of the other drives (off-diagonal entries of a matrix C with zero
  diagonal, rows scaled to ``coupling``): y += C lowpass(u);
* transducer noise of ``noise_pct`` % of the nominal full scale (1 unit).

Filtered in chunks with carried state (``lfilter`` with ``zi`` on samples x channels), so a
playout of 24 x 921 600 samples holds its output and chunk-sized temporaries only. The same
kernel serves :class:`ScaleRig` (``play(drive) -> response`` for the Python API) and
:func:`scale_rig_model` (a ``rig_sim`` :class:`~rig_sim.core.base.RigModel` for a ROS node).
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np
from scipy.signal import bilinear, lfilter

CHUNK = 65536
DRIVE_LIMIT = 12.0        # per drive channel: 12 x the target's RMS of 1
RESPONSE_LIMIT = 15.0


class ScaleKernel:
    """The plant's coefficients and a chunked, state-carrying filter (see the module docstring)."""

    def __init__(self, channels: int, sample_rate: float, *, coupling: float = 0.05, noise_pct: float = 0.01,
                 seed: int = 0) -> None:
        self.channels = int(channels)
        self.sample_rate = float(sample_rate)
        fs = self.sample_rate
        fn = np.linspace(14.0, 30.0, self.channels) if self.channels > 1 else np.array([20.0])
        self.diag = []
        for f in fn:                                   # bilinear, prewarped at f_n
            wn = 2 * np.pi * f
            k = wn / np.tan(wn / (2 * fs))
            b, a = bilinear([wn ** 2], [1.0, 2 * 0.5 * wn, wn ** 2], fs=k / 2)
            self.diag.append((np.asarray(b), np.asarray(a)))
        wc = 2 * np.pi * 8.0
        self.cb, self.ca = bilinear([wc], [1.0, wc], fs=fs)
        rng = np.random.default_rng(1234 + self.channels)
        c = rng.uniform(-1.0, 1.0, (self.channels, self.channels))
        np.fill_diagonal(c, 0.0)
        rows = np.abs(c).sum(axis=1, keepdims=True)
        self.c = (coupling * c / np.where(rows > 0, rows, 1.0)).T.copy()    # y += lowpass(u) @ c
        self.noise_rms = noise_pct / 100.0
        self.rng = np.random.default_rng(seed)

    def initial_state(self) -> dict:
        return {"diag": [np.zeros(max(b.size, a.size) - 1) for b, a in self.diag],
                "coupling": np.zeros((max(self.cb.size, self.ca.size) - 1, self.channels))}

    def filter(self, drive: np.ndarray, out: np.ndarray, state: dict) -> None:
        """``out[:] = plant(drive)`` chunk by chunk, carrying ``state``; ``out`` may not alias ``drive``."""
        n = drive.shape[0]
        for a in range(0, n, CHUNK):
            b = min(a + CHUNK, n)
            xt = np.ascontiguousarray(drive[a:b].T)                # channels x chunk: contiguous rows
            low, zc = lfilter(self.cb, self.ca, xt, axis=1, zi=state["coupling"].T)
            state["coupling"] = zc.T
            yt = self.c.T @ low
            for i, (bb, aa) in enumerate(self.diag):
                yi, state["diag"][i] = lfilter(bb, aa, xt[i], zi=state["diag"][i])
                yt[i] += yi
            if self.noise_rms > 0:
                yt += self.rng.standard_normal(yt.shape, dtype=np.float32) * np.float32(self.noise_rms)
            out[a:b] = yt.T

    def frequency_response(self, freqs: np.ndarray) -> np.ndarray:
        """The true FRF (F, N, N), for checks."""
        zinv = np.exp(-2j * np.pi * np.asarray(freqs) / self.sample_rate)
        low = np.polyval(self.cb[::-1], zinv) / np.polyval(self.ca[::-1], zinv)
        g = low[:, None, None] * self.c.T[None, :, :]
        for i, (b, a) in enumerate(self.diag):
            g[:, i, i] += np.polyval(b[::-1], zinv) / np.polyval(a[::-1], zinv)
        return g


class ScaleRig:
    """The stand-in rig for ``run_campaign``: ``play(drive) -> response`` with the rig's play times.

    ``plays`` lists ``(purpose, t_start, t_end)`` (``time.perf_counter``) of every play, so a
    benchmark can take the rig's own time out of the campaign's wall time.
    """

    def __init__(self, channels: int, sample_rate: float = 512.0, **kwargs: float) -> None:
        self.kernel = ScaleKernel(channels, sample_rate, **kwargs)
        self.sample_rate = float(sample_rate)
        self.drive_channels = [f"u{i + 1:02d}" for i in range(channels)]
        self.response_channels = [f"y{i + 1:02d}" for i in range(channels)]
        self.drive_limits = np.full(channels, DRIVE_LIMIT)
        self.response_limits = np.full(channels, RESPONSE_LIMIT)
        self.name = f"scale-linear-{channels}"
        self.plays: list[tuple[str, float, float]] = []

    def play(self, drive: np.ndarray, purpose: str = "", iteration: int = -1) -> np.ndarray:
        t0 = time.perf_counter()
        out = np.empty((drive.shape[0], self.kernel.channels))
        self.kernel.filter(drive, out, self.kernel.initial_state())
        self.plays.append((purpose, t0, time.perf_counter()))
        return out


def synthetic_target(channels: int, seconds: float, sample_rate: float, *, seed: int = 7,
                     band: tuple[float, float] = (0.5, 25.0)) -> np.ndarray:
    """Band-limited Gaussian noise of unit RMS per channel with 1 s cosine ramps (float64)."""
    n = int(round(seconds * sample_rate))
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1.0 / sample_rate)
    keep = (f >= band[0]) & (f <= band[1])
    x = np.empty((n, channels))
    for c in range(channels):                      # one channel at a time: no n x N complex temporaries
        spec = np.zeros(f.size, dtype=np.complex128)
        k = int(keep.sum())
        spec[keep] = rng.standard_normal(k) + 1j * rng.standard_normal(k)
        col = np.fft.irfft(spec, n)
        x[:, c] = col / np.sqrt(np.mean(col ** 2))
    r = int(sample_rate)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(r) / r)
    x[:r] *= ramp[:, None]
    x[n - r:] *= ramp[::-1, None]
    return x


def scale_rig_model(channels: int, sample_rate: float = 512.0, noise_pct: Optional[float] = None,
                    seed: int = 0):
    """The same plant as a rig_sim ``RigModel`` (for a rig_sim node), limits as :class:`ScaleRig`."""
    from rig_sim.core.base import ChannelSpec, Playout, RigModel

    kernel = ScaleKernel(channels, sample_rate, seed=seed,
                         **({} if noise_pct is None or noise_pct < 0 else {"noise_pct": noise_pct}))

    class ScalePlayout(Playout):
        def __init__(self, model: RigModel, drive: np.ndarray, *, response_limits: bool = True) -> None:
            super().__init__(model, drive, response_limits=response_limits)
            self.state = kernel.initial_state()

        def _simulate_block(self, start: int, stop: int):
            out = np.empty((stop - start, channels))
            kernel.filter(self.drive[start:stop], out, self.state)
            return out, None

    class ScaleModel(RigModel):
        name = f"scale-linear-{channels}"

        def __init__(self) -> None:
            self.sample_rate = float(sample_rate)
            self.drives = [ChannelSpec(f"u{i + 1:02d}", "N", DRIVE_LIMIT) for i in range(channels)]
            self.responses = [ChannelSpec(f"y{i + 1:02d}", "N", RESPONSE_LIMIT) for i in range(channels)]

        def start_playout(self, drive: np.ndarray, *, response_limits: bool = True) -> Playout:
            return ScalePlayout(self, drive, response_limits=response_limits)

    return ScaleModel()


def run_node(channels: int, sample_rate: float, args: list[str]) -> int:
    """A rig_sim node (its topics, services and parameters) on the stand-in plant, until SIGINT/SIGTERM.

    Every drive received and every result published is logged with a wall-clock stamp
    (``scale-rig: drive <id> received ...``) for scripts/benchmark_scale_ros.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from rig_sim.node import RigSimNode
    from rig_sim.stopping import stop_on_signals

    stop = stop_on_signals()
    rclpy.init(args=["scale_rig", *args], signal_handler_options=SignalHandlerOptions.NO)

    class StampedRig(RigSimNode):
        def _queue(self, req):  # noqa: ANN001 - a whole drive (one message or reassembled pieces)
            print(f"scale-rig: {time.time():.6f} drive {req.drive_id} received", flush=True)
            super()._queue(req)

        def _publish_outcome(self, outcome):  # noqa: ANN001
            t0 = time.time()
            super()._publish_outcome(outcome)
            print(f"scale-rig: {t0:.6f} result {outcome.request.drive_id} publishing; published in "
                  f"{time.time() - t0:.3f} s", flush=True)

    node = StampedRig(node_name="rig_sim", model=scale_rig_model(channels, sample_rate))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    finally:
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    import argparse
    import sys
    ap = argparse.ArgumentParser(description="the stand-in N-channel linear rig as a rig_sim node")
    ap.add_argument("--channels", type=int, default=24)
    ap.add_argument("--sample-rate", type=float, default=512.0)
    ns, rest = ap.parse_known_args()
    sys.exit(run_node(ns.channels, ns.sample_rate, rest))
