"""Playing a drive on a rig for the campaign: tags, timing, checks of the response, observers.

A rig is any object with ``sample_rate`` (Hz) and ``play(drive) -> response`` (samples x
channels numpy arrays). If ``play`` accepts the keyword arguments ``purpose`` and
``iteration`` they are passed (a ROS rig tags its drive messages with them).
"""
from __future__ import annotations

import inspect
import time
from typing import Any, Callable, Protocol, cast

import numpy as np

from .results import Observer


class Rig(Protocol):
    """What the campaign needs of a rig."""

    sample_rate: float

    def play(self, drive: np.ndarray) -> np.ndarray: ...


class RigFailure(RuntimeError):
    """The rig did not give a usable response: it raised, or returned NaN/Inf or a wrong shape."""


def accepts_tags(play: Callable[..., Any]) -> bool:
    """Whether ``play`` takes the keyword arguments ``purpose`` and ``iteration``."""
    try:
        params = inspect.signature(play).parameters
    except (TypeError, ValueError):
        return False
    if any(p.kind == inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return True
    return "purpose" in params and "iteration" in params


class RigPort:
    """Plays drives on one rig and checks what comes back (a response for every drive sample)."""

    def __init__(self, rig: Rig, observer: Observer) -> None:
        self.rig = rig
        self.observer = observer
        self.tagged = accepts_tags(rig.play)

    def play(self, purpose: str, iteration: int, drive: np.ndarray, response_channels: int) -> tuple[np.ndarray, float]:
        """Play ``drive``; returns (response, seconds). RigFailure on any failure of the rig."""
        self.observer.playout_started(purpose, iteration, drive)
        t0 = time.perf_counter()
        try:
            if self.tagged:
                raw = cast(Any, self.rig).play(drive, purpose=purpose, iteration=iteration)
            else:
                raw = self.rig.play(drive)
        except RigFailure:
            raise
        except Exception as exc:
            raise RigFailure(_one_line(exc)) from exc
        return check_response(raw, drive.shape[0], response_channels), time.perf_counter() - t0


def check_response(raw: Any, num_samples: int, response_channels: int) -> np.ndarray:
    """The rig's answer as a float64 samples x channels array; RigFailure if it is not one."""
    try:
        response = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise RigFailure(f"rig response: not a numeric array ({exc})") from None
    if response.ndim == 1:
        response = response[:, None]
    if response.shape != (num_samples, response_channels):
        raise RigFailure(f"rig response: shape {response.shape}, expected ({num_samples}, {response_channels})")
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(np.sum(response)):  # NaN and Inf propagate through the sum: all finite
            return response
    bad = ~np.isfinite(response)
    if bad.any():
        i, c = np.argwhere(bad)[0]
        raise RigFailure(f"rig response: non-finite value {float(response[i, c])!r} in channel {int(c) + 1} "
                         f"at sample {int(i)}")
    return response


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
