"""The shipped example drive set: three road events of different character for the default rig's
front-left corner, as a road load data acquisition would record them (512 Hz, kN).

Used by ``scripts/make_example_set`` to build ``ilc_drivefile/data/example_set/*.rsp``; not part
of the runtime package. Each event is :func:`road_target.synthesize_road_target` (the quarter-car
front corner of the default target, docs/default_target.md) with its own road, speed, road
features and manoeuvre, sampled at 512 Hz after a 100 Hz anti-aliasing low-pass (so, as in a real
acquisition, some content lies above the rig's 50 Hz control band), in kN. docs/driveset.md
describes the events and their statistics.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from ilc_drivefile.core.records import TimeHistory
from road_target import G, _pulse, synthesize_road_target

#: the rate and unit of the example set's files (a wheel force transducer's acquisition)
RATE_HZ = 512.0
UNITS = "kN"
#: the acquisition's anti-aliasing low-pass before decimation to RATE_HZ
CUTOFF_HZ = 100.0


def _weave(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A driver on a rough section: braking and accelerating at +-0.25 g (0.15 Hz) while weaving at
    +-0.3 g (0.25 Hz)."""
    window = _pulse(t, 1.0, 15.0, 1.0)
    return (0.25 * G * np.sin(2 * np.pi * 0.15 * t) * window, 0.3 * G * np.sin(2 * np.pi * 0.25 * t) * window)


def _brake_before_pothole(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Braking at 0.5 g (1.5-3.2 s) before the pothole, accelerating at 0.3 g out of it (5.0-7.0 s), through
    a left-hand bend at 0.4 g (0.5-5.5 s) and a right-hand one at 0.4 g (6.5-11.0 s)."""
    ax = -0.5 * G * _pulse(t, 1.5, 3.2, 0.35) + 0.3 * G * _pulse(t, 5.0, 7.0, 0.4)
    return ax, 0.4 * G * _pulse(t, 0.5, 5.5, 0.8) - 0.4 * G * _pulse(t, 6.5, 11.0, 0.8)


def _brake_and_corner(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hard braking at 0.8 g (1.5-3.5 s), a left-hand corner at 0.6 g (5.5-10.5 s), a right-hand one
    at 0.5 g (11.5-16.0 s), and accelerating out of it at 0.3 g (16.5-18.5 s)."""
    ax = -0.8 * G * _pulse(t, 1.5, 3.5, 0.4) + 0.3 * G * _pulse(t, 16.5, 18.5, 0.5)
    ay = 0.6 * G * _pulse(t, 5.5, 10.5, 0.8) - 0.5 * G * _pulse(t, 11.5, 16.0, 0.8)
    return ax, ay


#: name -> (what it is, synthesis keyword arguments)
EVENTS: dict[str, tuple[str, dict]] = {
    "rough_road": ("proving-ground rough road: ISO 8608 class D at 50 km/h, braking and accelerating while "
                   "weaving, 16 s",
                   dict(seed=101, duration=16.0, road_class="D", speed_kmh=50.0, accel=_weave)),
    "pothole": ("a pothole (25 mm deep, 0.4 m long) at 4 s and a bump (20 mm, 0.3 m) at 8 s on a class C road at "
                "40 km/h through a left-hand and a right-hand bend, braking before the pothole and accelerating out of "
                "it, 12 s",
                dict(seed=202, duration=12.0, road_class="C", speed_kmh=40.0, accel=_brake_before_pothole,
                     obstacles=((4.0, -0.025, 0.4), (8.0, 0.02, 0.3)))),
    "brake_corner": ("hard braking from 80 km/h at 0.8 g, a left-hand corner at 0.6 g and a right-hand one at "
                     "0.5 g on a class C road, 20 s",
                     dict(seed=303, duration=20.0, road_class="C", speed_kmh=80.0, accel=_brake_and_corner)),
}


def synthesize_event(name: str) -> TimeHistory:
    """One event of the example set: 512 Hz, kN, ``Fx_long``, ``Fy_lat``, ``Fz_vert``."""
    _, kwargs = EVENTS[name]
    th = synthesize_road_target(sample_rate=RATE_HZ, oversample=8, cutoff_hz=CUTOFF_HZ, units=UNITS, **kwargs)
    return TimeHistory(data=th.data, sample_rate=th.sample_rate, channel_names=th.channel_names, units=th.units,
                       source=f"example_set/{name}")


def events() -> dict[str, Callable[[], TimeHistory]]:
    """The events by name, in the schedule's order."""
    return {name: (lambda n=name: synthesize_event(n)) for name in EVENTS}
