"""RPC III reader/writer: round trips, a file built byte by byte, an independent implementation."""
from __future__ import annotations

import os
import struct
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ilc_drivefile.core import rpc3
from ilc_drivefile.core.files import read_time_history, write_time_history
from ilc_drivefile.core.records import InputError, TimeHistory


def make_th(n: int = 3000, channels: int = 3, rate: float = 256.0, seed: int = 0) -> TimeHistory:
    rng = np.random.default_rng(seed)
    data = rng.normal(size=(n, channels)) * np.array([1000.0, 20.0, 0.003, 5e4, 1.0])[:channels]
    names = tuple(f"ch {i} name" for i in range(channels))
    units = tuple(["N", "mm", "m", "N m", "°C"][i % 5] for i in range(channels))
    return TimeHistory(data, rate, names, units)


def rec(key: str, value: str, pad: bytes = b"\0") -> bytes:
    """One 128-byte header record: 32-byte key + 96-byte value, padded with ``pad``."""
    return key.encode("latin-1").ljust(32, pad) + value.encode("latin-1").ljust(96, pad)


# ---------------------------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 255, 256, 2048, 3001, 5376])
def test_float_round_trip_is_float32_exact(tmp_path, n):
    th = make_th(n)
    path = tmp_path / "x.rsp"
    write_time_history(path, th, data_type="FLOATING_POINT")
    back = read_time_history(path)
    assert back.num_samples == n
    assert back.channel_names == th.channel_names and back.units == th.units
    assert back.sample_rate == 256.0
    np.testing.assert_array_equal(back.data, th.data.astype(np.float32).astype(np.float64))
    assert back.source == str(path)


@pytest.mark.parametrize("n", [2, 1000, 4097])
def test_short_integer_round_trip_within_half_a_count(tmp_path, n):
    th = make_th(n, channels=5)
    path = tmp_path / "x.tim"
    write_time_history(path, th, data_type="SHORT_INTEGER")
    back = read_time_history(path)
    scale = np.abs(th.data).max(axis=0) / rpc3.INT_FULL_SCALE
    err = np.abs(back.data - th.data).max(axis=0)
    assert np.all(err <= 0.5 * scale * (1 + 1e-9)), (err, scale)
    # resolution: 16 bits of the channel's own peak, whatever its magnitude
    assert np.all(err / np.abs(th.data).max(axis=0) < 1.6e-5)
    assert back.channel_names == th.channel_names and back.units == th.units


def test_short_integer_zero_channel(tmp_path):
    data = np.zeros((100, 2))
    data[:, 1] = np.linspace(-1, 1, 100)
    th = TimeHistory(data, 100.0, ("zero", "ramp"), ("", "V"))
    write_time_history(tmp_path / "z.rsp", th, data_type="SHORT_INTEGER")
    back = read_time_history(tmp_path / "z.rsp")
    np.testing.assert_array_equal(back.data[:, 0], 0.0)
    assert np.abs(back.data[:, 1] - data[:, 1]).max() < 1 / 32752


@pytest.mark.parametrize("rate", [200.0, 204.8, 409.6, 1000.0, 1 / 3])
def test_sample_rate_round_trip(tmp_path, rate):
    th = make_th(300, rate=rate)
    write_time_history(tmp_path / "r.rsp", th)
    assert read_time_history(tmp_path / "r.rsp").sample_rate == pytest.approx(rate, rel=1e-12)


def test_drv_gets_time_type_drive(tmp_path):
    write_time_history(tmp_path / "a.drv", make_th(300))
    header = rpc3.parse_header((tmp_path / "a.drv").read_bytes())
    assert header["TIME_TYPE"] == "DRIVE"


def test_writer_layout(tmp_path):
    """The writer follows the documented layout: records, blocks, keys, demultiplexed groups."""
    th = make_th(3000, channels=2)
    blob = rpc3.encode_rpc3(th, data_type="SHORT_INTEGER", pts_per_frame=256, pts_per_group=1024)
    keys = [blob[i:i + 32].split(b"\0")[0].decode() for i in range(0, 3 * 128, 128)]
    assert keys == ["FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS"]
    header = rpc3.parse_header(blob)
    blocks = int(header["NUM_HEADER_BLOCKS"])
    assert int(header["NUM_PARAMS"]) == len(header) <= 4 * blocks
    for key in ("FILE_TYPE", "TIME_TYPE", "DELTA_T", "CHANNELS", "PTS_PER_FRAME", "PTS_PER_GROUP", "FRAMES",
                "DATA_TYPE", "INT_FULL_SCALE", "PARTITIONS", "BYPASS_FILTER", "HALF_FRAMES", "REPEATS",
                "DESC.CHAN_1", "UNITS.CHAN_2", "SCALE.CHAN_1", "LOWER_LIMIT.CHAN_2", "UPPER_LIMIT.CHAN_1"):
        assert key in header
    assert header["FRAMES"] == "12" and header["SAMPLES"] == "3000"
    data = blob[blocks * 512:]
    groups = 3  # 12 frames x 256 = 3072 points in groups of 1024
    assert len(data) == groups * 1024 * 2 * 2
    counts = np.frombuffer(data, "<i2").reshape(groups, 2, 1024)
    scale = [float(header["SCALE.CHAN_1"]), float(header["SCALE.CHAN_2"])]
    # group 1 holds points 1024..2047 of channel 2 right after those of channel 1
    np.testing.assert_allclose(counts[1, 1] * scale[1], th.data[1024:2048, 1], atol=scale[1])
    # the last group is padded with the last value
    assert np.all(counts[2, 0, 3000 - 2048:] == counts[2, 0, 3000 - 2048 - 1])


# ---------------------------------------------------------------------------------------------
# files written by other tools
# ---------------------------------------------------------------------------------------------
def build_file(records: list[bytes], body: bytes, blocks: int | None = None) -> bytes:
    """Header records padded to whole 512-byte blocks, then the data."""
    blocks = blocks if blocks is not None else -(-len(records) // 4)
    return b"".join(records).ljust(blocks * 512, b"\0") + body


def test_file_built_byte_by_byte_is_read_back(tmp_path):
    """A 2-channel SHORT_INTEGER file laid out by hand from the documented format.

    Lower-case and space-padded keys, an unknown key, FORMAT BINARY, no SAMPLES key, 2 frames of
    4 points per group of 8 points, 3 frames (12 points) stored in 2 groups (the last padded).
    """
    ch1 = np.arange(12, dtype=np.int16) * 100           # counts
    ch2 = -np.arange(12, dtype=np.int16) * 7
    pad = np.zeros(4, dtype=np.int16)
    body = b"".join(struct.pack("<8h", *blk) for blk in (ch1[:8], ch2[:8],
                                                           np.r_[ch1[8:], pad], np.r_[ch2[8:], pad]))
    records = [
        rec("FORMAT", "BINARY"),
        rec("NUM_HEADER_BLOCKS", "5"),
        rec("NUM_PARAMS", "19"),
        rec("file_type", "TIME_HISTORY", pad=b" "),
        rec("TIME_TYPE", "RESPONSE"),
        rec("DELTA_T", "4.882812E-03"),
        rec("CHANNELS", "2"),
        rec("PTS_PER_FRAME", "4"),
        rec("PTS_PER_GROUP", "8"),
        rec("FRAMES", "3"),
        rec("DATA_TYPE", "SHORT_INTEGER"),
        rec("INT_FULL_SCALE", "32752"),
        rec("DESC.CHAN_1", '"Left longitudinal"'),
        rec("UNITS.CHAN_1", "kN"),
        rec("SCALE.CHAN_1", "0.5"),
        rec("desc.chan_2", "Vertical", pad=b" "),
        rec("UNITS.CHAN_2", "mm"),
        rec("SCALE.CHAN_2", "2.0E-02"),
        rec("VENDOR_SPECIFIC_KEY", "whatever"),
        rec("IGNORED_AFTER_NUM_PARAMS", "garbage"),
    ]
    path = tmp_path / "hand.rsp"
    path.write_bytes(build_file(records, body, blocks=5))
    th = read_time_history(path)
    assert th.channel_names == ("Left longitudinal", "Vertical")
    assert th.units == ("kN", "mm")
    assert th.sample_rate == 204.8
    np.testing.assert_allclose(th.data[:, 0], ch1 * 0.5)
    np.testing.assert_allclose(th.data[:, 1], ch2 * 0.02)


def test_big_endian_float_and_short_last_group(tmp_path):
    """BINARY_IEEE_BIG_END float data whose last group is stored short (only the frames used)."""
    x = np.linspace(-1, 1, 6, dtype=">f4")
    y = np.linspace(5, 10, 6, dtype=">f4")
    body = x[:4].tobytes() + y[:4].tobytes() + x[4:].tobytes() + y[4:].tobytes()
    records = [rec("FORMAT", "BINARY_IEEE_BIG_END"), rec("NUM_HEADER_BLOCKS", "3"), rec("NUM_PARAMS", "12"),
               rec("CHANNELS", "2"), rec("DELTA_T", "0.01"), rec("PTS_PER_FRAME", "2"),
               rec("PTS_PER_GROUP", "4"), rec("FRAMES", "3"), rec("DATA_TYPE", "FLOATING_POINT"),
               rec("DESC.CHAN_1", "x"), rec("DESC.CHAN_2", "y"), rec("HALF_FRAMES", "0")]
    path = tmp_path / "be.rpc"
    path.write_bytes(build_file(records, body))
    th = read_time_history(path)
    np.testing.assert_allclose(th.data[:, 0], x)
    np.testing.assert_allclose(th.data[:, 1], y)
    assert th.units == ("", "") and th.sample_rate == 100.0


def test_trailing_bytes_after_data_are_ignored(tmp_path):
    blob = rpc3.encode_rpc3(make_th(300)) + b"\0" * 300
    th = rpc3.decode_rpc3(blob)
    assert th.num_samples == 300


# ---------------------------------------------------------------------------------------------
# an independent implementation (PyPI package rpc3-file, module rpc3)
# ---------------------------------------------------------------------------------------------
@pytest.fixture()
def ext_rpc3():
    mod = pytest.importorskip("rpc3.rpc3", reason="independent RPC III implementation rpc3-file not installed")
    mod.progressbar = False
    return mod


@pytest.mark.parametrize("datatype", [int, float])
@pytest.mark.parametrize("omit_samples", [False, True])
def test_read_file_written_by_rpc3_file(tmp_path, ext_rpc3, datatype, omit_samples):
    th = make_th(2048 * 3, channels=3, rate=512.0)
    channels = [ext_rpc3.Channel(name=n, unit=u, dt=1 / 512, data=th.data[:, i])
                for i, (n, u) in enumerate(zip(th.channel_names, th.units))]
    path = str(tmp_path / "ext.rsp")
    ext_rpc3.write(path, channels, datatype=datatype, overwrite=True, omit_samples_param=omit_samples)
    back = read_time_history(path)
    assert back.channel_names == th.channel_names and back.units == th.units
    assert back.sample_rate == 512.0 and back.num_samples == th.num_samples
    tol = np.abs(th.data).max(axis=0) / 32752 * 0.51 if datatype is int else np.abs(th.data).max(axis=0) * 1e-7
    assert np.all(np.abs(back.data - th.data).max(axis=0) <= tol)


@pytest.mark.parametrize("data_type", ["SHORT_INTEGER", "FLOATING_POINT"])
def test_rpc3_file_reads_our_file(tmp_path, ext_rpc3, data_type):
    th = make_th(3000)
    path = tmp_path / "ours.rsp"
    write_time_history(path, th, data_type=data_type)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        channels, _ = ext_rpc3.read(str(path))
    assert [c.name for c in channels] == list(th.channel_names)
    assert [c.unit for c in channels] == list(th.units)
    ours = read_time_history(path)
    for i, c in enumerate(channels):
        assert c.data.size == 3000
        assert c.dt == pytest.approx(1 / 256)
        np.testing.assert_allclose(c.data, ours.data[:, i], rtol=1e-6, atol=1e-9 * np.abs(ours.data[:, i]).max())


# ---------------------------------------------------------------------------------------------
# atomic writes and random bytes
# ---------------------------------------------------------------------------------------------
def test_write_is_atomic_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.rsp"
    write_time_history(path, make_th(300))
    before = path.read_bytes()
    bad = TimeHistory(np.zeros((10, 1)), 256.0, ("x" * 200,), ("N",))  # name too long for a record
    with pytest.raises(InputError) as err:
        write_time_history(path, bad)
    assert "DESC.CHAN_1" in str(err.value) and str(path) in str(err.value)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["a.rsp"]


def _valid_prefix() -> bytes:
    return rpc3.encode_rpc3(make_th(40, channels=2), data_type="SHORT_INTEGER", pts_per_frame=16, pts_per_group=32)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(
    st.binary(max_size=3000),
    # mutate a valid file: corrupt bytes anywhere, or truncate it
    st.tuples(st.integers(0, len(_valid_prefix()) - 1), st.binary(min_size=1, max_size=64))
      .map(lambda t: (_valid_prefix()[:t[0]] + t[1] + _valid_prefix()[t[0] + len(t[1]):])),
    st.integers(0, len(_valid_prefix())).map(lambda k: _valid_prefix()[:k]),
))
def test_random_bytes_raise_only_input_error(tmp_path, blob):
    path = tmp_path / "fuzz.rsp"
    path.write_bytes(blob)
    try:
        th = read_time_history(path)
    except InputError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith(str(path) + ": ")
        with pytest.raises(InputError):                  # the in-memory decoder agrees
            rpc3.decode_rpc3(blob)
    else:
        np.testing.assert_array_equal(rpc3.decode_rpc3(blob).data, th.data)


def test_failed_replace_removes_temporary_and_keeps_old_file(tmp_path, monkeypatch):
    from ilc_drivefile.core import files

    path = tmp_path / "keep.csv"
    write_time_history(path, make_th(50))
    os.chmod(path, 0o640)
    before = path.read_bytes()

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(files.os, "replace", broken_replace)
    with pytest.raises(OSError):
        write_time_history(path, make_th(60))
    monkeypatch.undo()
    assert path.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["keep.csv"]
    write_time_history(path, make_th(70))
    assert (path.stat().st_mode & 0o777) == 0o640 and read_time_history(path).num_samples == 70
