"""CSV time histories: round trips, both header conventions, time column, random bytes."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ilc_drivefile.core import csvio
from ilc_drivefile.core.files import read_time_history, write_time_history
from ilc_drivefile.core.records import InputError, TimeHistory


def make_th(n: int = 500, rate: float = 256.0) -> TimeHistory:
    rng = np.random.default_rng(1)
    return TimeHistory(rng.normal(size=(n, 3)) * [3000.0, 1e-3, 7.0], rate,
                       ("Fx_long", "Fy, lateral", 'odd "name" [x]'), ("N", "m", ""))


@pytest.mark.parametrize("time_column", [True, False])
def test_round_trip_is_exact(tmp_path, time_column):
    th = make_th()
    path = tmp_path / "t.csv"
    write_time_history(path, th, time_column=time_column)
    back = read_time_history(path, sample_rate=None if time_column else 256.0)
    np.testing.assert_array_equal(back.data, th.data)
    assert back.channel_names == th.channel_names and back.units == th.units
    assert back.sample_rate == 256.0


def test_written_header_convention(tmp_path):
    th = TimeHistory(np.zeros((3, 2)), 100.0, ("a", "b"), ("N", "kN"))
    text = csvio.encode_csv(th)
    assert text.splitlines()[0] == "time [s],a [N],b [kN]"
    assert text.splitlines()[2] == "0.01,0.0,0.0"


def test_units_line_convention_and_time_in_ms(tmp_path):
    path = tmp_path / "u.csv"
    path.write_text("Time;Fx;Fz\nms;N;kN\n0;1;2\n5;3;4\n10;5;6\n")
    th = read_time_history(path)
    assert th.channel_names == ("Fx", "Fz") and th.units == ("N", "kN")
    assert th.sample_rate == 200.0
    np.testing.assert_array_equal(th.data, [[1, 2], [3, 4], [5, 6]])


def test_bom_comments_tabs_blank_lines_and_rounded_time(tmp_path):
    t = np.arange(50) / 256.0
    lines = ["# exported by some logger", "t [s]\tch1 [V]"] + [f"{ti:.6f}\t{i}" for i, ti in enumerate(t)]
    lines.insert(10, "")
    path = tmp_path / "b.csv"
    path.write_bytes(("\ufeff" + "\r\n".join(lines) + "\r\n").encode("utf-8"))
    th = read_time_history(path)
    assert th.sample_rate == 256.0 and th.channel_names == ("ch1",) and th.units == ("V",)
    assert th.num_samples == 50


def test_stated_sample_rate_must_match_time_column(tmp_path):
    path = tmp_path / "m.csv"
    write_time_history(path, make_th())
    with pytest.raises(InputError, match=r"sample_rate: time column gives 256 Hz"):
        read_time_history(path, sample_rate=200.0)
    assert read_time_history(path, sample_rate=256.0).sample_rate == 256.0


def test_no_time_column_needs_a_sample_rate(tmp_path):
    path = tmp_path / "n.csv"
    path.write_text("a,b\n1,2\n3,4\n")
    with pytest.raises(InputError) as err:
        read_time_history(path)
    assert str(err.value).startswith(f"{path}: sample_rate: ")
    assert read_time_history(path, sample_rate=50).sample_rate == 50.0


def test_split_name_unit():
    assert csvio.split_name_unit("Fz_vert [N]") == ("Fz_vert", "N")
    assert csvio.split_name_unit("Fz_vert") == ("Fz_vert", "")
    assert csvio.split_name_unit("a [b] []") == ("a [b]", "")


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(
    st.binary(max_size=2000),
    st.text(alphabet=st.sampled_from(list("0123456789.,;\t\n\r-+eE \"#[]tnaif")), max_size=400)
      .map(lambda s: ("time [s],x [N]\n" + s).encode()),
))
def test_random_bytes_raise_only_input_error(tmp_path, blob):
    path = tmp_path / "fuzz.csv"
    path.write_bytes(blob)
    for rate in (None, 100.0):
        try:
            th = read_time_history(path, sample_rate=rate)
        except InputError as exc:
            msg = str(exc)
            assert "\n" not in msg and msg.startswith(str(path) + ": ")
        else:                                             # the text decoder agrees
            np.testing.assert_array_equal(csvio.decode_csv(blob.decode("utf-8-sig"), sample_rate=rate).data, th.data)
