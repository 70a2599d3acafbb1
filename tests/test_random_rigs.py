"""Rigs drawn at random (rig_sim.core.random_rigs): reproducible, inside their ranges, built as drawn."""
from __future__ import annotations

import numpy as np
import pytest

from rig_sim.core.params import SuspensionParams
from rig_sim.core.random_rigs import RIG_KINDS, VEHICLE_RANGES, draw_rig, draw_rigs
from rig_sim.core.suspension import SuspensionRig
from rig_sim.core.vehicle import FullVehicleRig


def test_same_seed_same_rigs_other_seed_other_rigs():
    a, b = draw_rigs("corner", 6, seed=3), draw_rigs("corner", 6, seed=3)
    assert [r.drawn for r in a] == [r.drawn for r in b]
    assert [r.drawn for r in a] != [r.drawn for r in draw_rigs("corner", 6, seed=4)]
    assert [r.name for r in a] == [f"corner{i}" for i in range(6)]


@pytest.mark.parametrize("kind", list(RIG_KINDS))
def test_draws_stay_in_their_ranges(kind):
    ranges = RIG_KINDS[kind]
    seen: set[str] = set()
    for rig in draw_rigs(kind, 40, seed=1):
        assert 2 <= len(rig.drawn) <= 4
        for key, value in rig.drawn.items():
            lo, hi = ranges[key]
            assert lo <= value <= hi, (key, value)
        seen.update(rig.drawn)
        assert rig.target_scale == rig.drawn.get("target_scale", 1.0)
    assert seen == set(ranges)                     # 40 draws touch every key


def test_corner_is_built_with_the_drawn_parameters():
    rng = np.random.default_rng(0)
    for _ in range(30):
        rig = draw_rig("corner", rng, min_keys=4, max_keys=4)
        if "valve_flow_z" in rig.drawn and "noise" in rig.drawn:
            break
    else:                                          # pragma: no cover - the seed above has one
        pytest.fail("no draw with a valve flow and a noise level")
    built = rig.make(seed=5)
    assert isinstance(built, SuspensionRig)
    assert built.params.valve_rated_flow[2] == rig.drawn["valve_flow_z"]
    assert built.params.valve_rated_flow[:2] == SuspensionParams().valve_rated_flow[:2]   # only the vertical drawn
    for key, value in rig.drawn.items():
        if key in ("valve_flow_z", "noise", "target_scale"):
            continue
        assert getattr(built.params, key) == value
    y = built.play(np.zeros((256, 3)))
    assert y.shape == (256, 3) and np.all(np.isfinite(y))


def test_vehicle_is_built_with_the_drawn_parameters():
    rig = next(r for r in draw_rigs("vehicle", 20, seed=2) if set(r.drawn) - {"noise", "target_scale"})
    built = rig.make(seed=0)
    assert isinstance(built, FullVehicleRig)
    for key, value in rig.drawn.items():
        if key not in ("noise", "target_scale"):
            assert getattr(built.params, key) == value
    assert set(VEHICLE_RANGES) >= set(rig.drawn)


def test_bad_kind_and_key_counts_say_why():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="kind 'truck' is unknown; choose one of corner, vehicle"):
        draw_rig("truck", rng)
    with pytest.raises(ValueError, match="keys per rig"):
        draw_rig("corner", rng, min_keys=3, max_keys=2)
