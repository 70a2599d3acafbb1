"""iterate's parameter table: every bad value is one ParameterError naming the parameter, an
integer given for a float is that float, and no generated value raises anything else."""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ilc_drivefile.parameters import PARAMETER_TABLE, PARAMETERS, ParameterError, check_for_rig, settings_from_values

NAN, INF = float("nan"), float("inf")

#: (parameter values, the parameter the error must name, a word of the reason)
BAD = [
    ({"gain": NAN}, "gain", "finite"),
    ({"gain": -0.5}, "gain", "must be in"),
    ({"gain": 0}, "gain", "must be in"),
    ({"gain": "high"}, "gain", "number"),
    ({"gain": True}, "gain", "number"),
    ({"tolerance_pct": INF}, "tolerance_pct", "finite"),
    ({"tolerance_pct": 0.0}, "tolerance_pct", "must be in"),
    ({"rig_timeout_s": NAN}, "rig_timeout_s", "finite"),
    ({"response_timeout_s": -1.0}, "response_timeout_s", "must be in"),
    ({"identification_level": INF}, "identification_level", "finite"),
    ({"identification_level": 50.0}, "identification_level", "must be in"),
    ({"identification_s": -1.0}, "identification_s", "must be in"),
    ({"max_iterations": 5.5}, "max_iterations", "integer"),
    ({"max_iterations": -1}, "max_iterations", "must be in"),
    ({"max_iterations": "ten"}, "max_iterations", "number"),
    ({"seed": -1}, "seed", "must be in"),
    ({"seed": 2**70}, "seed", "must be in"),
    ({"nfft": 4}, "nfft", "must be in"),
    ({"band_low_hz": 10.0, "band_high_hz": 5.0}, "band_high_hz", "above band_low_hz"),
    ({"band_high_hz": -5.0}, "band_high_hz", "must be in"),
    ({"method": "newton"}, "method", "one of"),
    ({"variant": "fastest"}, "variant", "one of"),
    ({"drive_format": "int16"}, "drive_format", "one of"),
    ({"channel_map": "Fx_long"}, "channel_map", "target=rig"),
    ({"channel_map": "a=,b=c"}, "channel_map", "target=rig"),
    ({"channel_map": "Fx_long=Fy_lat,Fx_long=Fx_long"}, "channel_map", "'Fx_long' is mapped twice"),
    ({"channel_map": "a=Fx_long,b=Fx_long"}, "channel_map", "rig channel 'Fx_long' is given to two"),
    ({"output_dir": ""}, "output_dir", "empty"),
    ({"output_dir": "  "}, "output_dir", "empty"),
    ({"save_iteration_drives": "yes"}, "save_iteration_drives", "true or false"),
    ({"sample_rate": -256.0}, "sample_rate", "must be in"),
    ({"step": 0.0}, "step", "must be in"),
    ({"initial_level": 1.5}, "initial_level", "must be in"),
    ({"no_such_parameter": 1}, "no_such_parameter", "unknown"),
]


def test_a_channel_map_repeating_the_same_pair_is_not_a_contradiction():
    s = settings_from_values({"channel_map": "a=Fx_long, a=Fx_long, b=Fy_lat"})
    assert s.channel_mapping() == {"a": "Fx_long", "b": "Fy_lat"}


@pytest.mark.parametrize("values,name,word", BAD, ids=[f"{n}-{i}" for i, (_, n, _) in enumerate(BAD)])
def test_a_bad_value_names_its_parameter_in_one_line(values, name, word):
    with pytest.raises(ParameterError) as exc:
        settings_from_values(values)
    msg = str(exc.value)
    assert exc.value.name == name and msg.startswith(f"parameter {name}: "), msg
    assert word in msg and "\n" not in msg and "np." not in msg, msg


def test_integers_for_floats_and_integral_floats_for_integers_are_taken():
    s = settings_from_values({"gain": 1, "tolerance_pct": 2, "max_iterations": 5.0, "method": "classical",
                              "identification_s": 32, "nfft": 256.0})
    assert s.config.gain == 1.0 and isinstance(s.config.gain, float)
    assert s.config.tolerance_pct == 2.0 and s.config.max_iterations == 5 and s.config.nfft == 256
    assert isinstance(s.values["max_iterations"], int)


def test_the_band_must_lie_below_the_rigs_nyquist_frequency():
    s = settings_from_values({"band_high_hz": 200.0})
    with pytest.raises(ParameterError, match="band_high_hz.*Nyquist frequency 128 Hz"):
        check_for_rig(s, 256.0)
    check_for_rig(s, 512.0)
    with pytest.raises(ParameterError, match="sample_rate"):
        check_for_rig(settings_from_values({"sample_rate": 200.0, "target_resample": False}), 256.0)
    check_for_rig(settings_from_values({"sample_rate": 512.0}), 256.0)      # the target is resampled


def test_the_defaults_are_valid_and_every_parameter_has_a_description():
    s = settings_from_values({})
    assert s.values == {p.name: p.default for p in PARAMETERS}
    assert all(p.description for p in PARAMETERS)


_ANY = st.one_of(st.none(), st.booleans(), st.integers(min_value=-2**80, max_value=2**80),
                 st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                 st.lists(st.floats(), max_size=3), st.sampled_from(["qnilc", "classical", "fast", "paper", "float",
                                                                    "short", "latest", "a=b"]))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(sorted(PARAMETER_TABLE)), _ANY, max_size=6))
def test_no_generated_value_raises_anything_but_a_parameter_error(values):
    try:
        s = settings_from_values(values)
    except ParameterError as exc:
        assert str(exc).startswith(f"parameter {exc.name}: ") and "\n" not in str(exc)
        return
    for name, value in s.values.items():                  # what passed is finite and of its type
        assert isinstance(value, PARAMETER_TABLE[name].kind)
        if isinstance(value, float):
            assert math.isfinite(value)
