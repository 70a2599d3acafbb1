"""Messages of the file layer (plain numbers, no binary content, decimal commas) and the length guard."""
from __future__ import annotations

import struct
import tracemalloc
import zlib

import numpy as np
import pytest

from ilc_drivefile.core import csvio, rpc3
from ilc_drivefile.core.files import (check_against_rig, check_length, read_time_history, record_size,
                                      write_time_history)
from ilc_drivefile.core.records import InputError, RecordSize, TimeHistory, plain


def png_bytes() -> bytes:
    """A real 4 x 4 PNG image."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 4, 4, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\0" * 52)) + chunk(b"IEND", b""))


def ascii_line(msg: str) -> bool:
    return all(" " <= c <= "~" for c in msg)


def error_of(path) -> InputError:
    with pytest.raises(InputError) as err:
        read_time_history(path)
    return err.value


# ---------------------------------------------------------------------------------------------
# binary content never reaches a message
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".rsp", ".tim", ".drv", ".rpc"])
@pytest.mark.parametrize("copies", [1, 40])                  # shorter and longer than a header block
def test_png_renamed_rpc3(tmp_path, suffix, copies):
    path = tmp_path / f"picture{suffix}"
    path.write_bytes(png_bytes() * copies)
    assert str(error_of(path)) == f"{path}: FORMAT: not an RPC III file (starts with bytes 89 50 4e 47 0d 0a 1a 0a ...)"


def test_png_renamed_csv(tmp_path):
    path = tmp_path / "picture.csv"
    path.write_bytes(png_bytes())
    msg = str(error_of(path))
    assert msg == f"{path}: encoding: not a text file (starts with bytes 89 50 4e 47 0d 0a 1a 0a ...): NUL byte at offset 8"


def test_latin1_binary_in_csv_start(tmp_path):
    path = tmp_path / "latin1.csv"
    path.write_bytes(b"time;Kraft [N]\n0;1\n\xb0\n")
    msg = str(error_of(path))
    assert msg == f"{path}: encoding: not UTF-8 text (byte 0xb0 at offset 19)"


def test_header_garbage_is_escaped_to_ascii(tmp_path):
    blob = bytearray(rpc3.encode_rpc3(TimeHistory(np.zeros((4, 1)), 100.0, ("x",), ("",)), date="x"))
    i = blob.index(b"CHANNELS\0") + 32
    blob[i:i + 4] = b"\xe9\x01\x7f\x00"
    path = tmp_path / "garbage.rsp"
    path.write_bytes(bytes(blob))
    msg = str(error_of(path))
    assert msg == f"{path}: CHANNELS: not an integer: '\\xe9\\x01\\x7f'" and ascii_line(msg)


def test_fuzzed_headers_give_ascii_one_line_messages(tmp_path):
    base = rpc3.encode_rpc3(TimeHistory(np.ones((40, 2)), 100.0, ("a", "b"), ("N", "N")), date="x")
    rng = np.random.default_rng(5)
    path = tmp_path / "f.rsp"
    messages = set()
    for _ in range(300):
        blob = bytearray(base)
        at = int(rng.integers(0, 1536))
        blob[at:at + 8] = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
        path.write_bytes(bytes(blob))
        try:
            read_time_history(path)
        except InputError as exc:
            messages.add(str(exc))
    assert len(messages) > 20
    assert all(ascii_line(m) for m in messages), [m for m in messages if not ascii_line(m)][:3]


# ---------------------------------------------------------------------------------------------
# numbers print plain
# ---------------------------------------------------------------------------------------------
def test_plain():
    assert [plain(x) for x in (np.float64(0.1953125), np.float32(256.0), 204.8, np.int64(3), float("nan"),
                               -np.inf, 1e-320, 1e20)] == ["0.1953125", "256", "204.8", "3", "nan", "-inf",
                                                           "1e-320", "1e+20"]


def test_no_numpy_reprs_in_messages(tmp_path):
    th = TimeHistory(np.zeros((10, 1)), np.float64(5.12), ("x",), ("N",), source="t.rsp")
    with pytest.raises(InputError) as err:
        check_against_rig(th, ("x",), np.float64(0.1953125))
    assert str(err.value) == "t.rsp: sample_rate: target is sampled at 5.12 Hz, the rig runs at 0.1953125 Hz"
    with pytest.raises(InputError, match=r"got -0\.1953125$"):
        TimeHistory(np.zeros((3, 1)), np.float64(-0.1953125), ("x",), ("N",))
    with pytest.raises(InputError, match=r"channel 'x': non-finite value nan at sample 1$"):
        TimeHistory(np.array([0.0, np.nan, 1.0]), 1.0, ("x",), ("N",))
    path = tmp_path / "r.csv"
    path.write_text("time,x\n0,1\n0.1953125,2\n0.1,3\n")
    assert str(error_of(path)).endswith("time: not increasing at line 4 (0.1953125 then 0.1)")
    write_time_history(tmp_path / "r.rsp", TimeHistory(np.zeros((10, 1)), 5.12, ("x",), ("N",)))
    with pytest.raises(InputError, match=r"file is sampled at 5\.12 Hz, 0\.1953125 Hz was stated$"):
        read_time_history(tmp_path / "r.rsp", sample_rate=np.float64(0.1953125))


# ---------------------------------------------------------------------------------------------
# decimal commas
# ---------------------------------------------------------------------------------------------
def test_semicolon_with_decimal_comma_is_read(tmp_path):
    path = tmp_path / "eu.csv"
    path.write_bytes("Time;Längskraft, vorn;Vertikalkraft\nms;kN;kN\n0;1,5;-2\n5;2,25;-1e-3\n10;3;0,5\n"
                     .encode("utf-8"))
    th = read_time_history(path)
    assert th.channel_names == ("Längskraft, vorn", "Vertikalkraft") and th.units == ("kN", "kN")
    assert th.sample_rate == 200.0
    np.testing.assert_array_equal(th.data, [[1.5, -2.0], [2.25, -1e-3], [3.0, 0.5]])


def test_tab_with_decimal_comma_is_read(tmp_path):
    path = tmp_path / "tab.csv"
    path.write_text("t [s]\tx\n0,0\t1,5\n0,5\t2\n1,0\t3,75\n")
    th = read_time_history(path)
    assert th.sample_rate == 2.0
    np.testing.assert_array_equal(th.data[:, 0], [1.5, 2.0, 3.75])


def test_decimal_comma_and_point_mixed_is_refused(tmp_path):
    path = tmp_path / "mixed.csv"
    path.write_text("time;x\n0;1,5\n0,01;2\n0,02;2.5\n")
    assert str(error_of(path)) == (f"{path}: line 4 column 'x': decimal point in '2.5', but line 2 uses a decimal "
                                   "comma: use one decimal mark")


def test_decimal_comma_with_comma_separators_is_a_ragged_row(tmp_path):
    path = tmp_path / "ambiguous.csv"
    path.write_text("time,x\n0,1,5\n0.01,2\n")
    assert "line 2: 3 values, expected 2 (ragged row)" in str(error_of(path))


# ---------------------------------------------------------------------------------------------
# the length guard
# ---------------------------------------------------------------------------------------------
def _record(n: int = 20_000, channels: int = 8) -> TimeHistory:
    return TimeHistory(np.ones((n, channels)), 256.0, tuple(f"c{i}" for i in range(channels)), ("N",) * channels)


def test_rpc3_length_guard_refuses_from_the_header(tmp_path):
    path = tmp_path / "long.rsp"
    write_time_history(path, _record())
    tracemalloc.start()
    try:
        with pytest.raises(InputError) as err:
            read_time_history(path, max_bytes=1_000_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(err.value) == (f"{path}: length: 20000 samples x 8 channel(s) (78.125 s at 256 Hz) need 1.28 MB "
                              "as float64, more than the limit of 1 MB")
    assert peak < 100_000                               # the header only, no data
    assert read_time_history(path, max_bytes=1_280_000).num_samples == 20_000


def test_csv_length_guard(tmp_path):
    path = tmp_path / "long.csv"
    write_time_history(path, _record(5000, 2))
    with pytest.raises(InputError, match=r"long\.csv: length: 5000 samples x 2 channel\(s\) \(19\.531 s at 256 Hz\) "
                                         r"need 0\.08 MB as float64, more than the limit of 0\.01 MB$"):
        read_time_history(path, max_bytes=10_000)
    assert read_time_history(path, max_bytes=80_000).num_samples == 5000
    no_time = tmp_path / "no_time.csv"
    write_time_history(no_time, _record(5000, 2), time_column=False)
    with pytest.raises(InputError, match=r"\(19\.531 s at 256 Hz\)"):
        read_time_history(no_time, sample_rate=256.0, max_bytes=10_000)


def test_record_size_and_check_length(tmp_path):
    th = _record(3000, 3)
    for name in ("s.rsp", "s.csv"):
        write_time_history(tmp_path / name, th)
        size = record_size(tmp_path / name)
        assert (size.samples, size.channels, size.sample_rate, size.nbytes) == (3000, 3, 256.0, 72_000)
        check_length(size, 72_000)
        with pytest.raises(InputError, match=r": length: 3000 samples x 3 channel\(s\) \(11\.719 s at 256 Hz\)"):
            check_length(size, 71_999)
    check_length(th, None)
    with pytest.raises(InputError, match=r"^<memory>: length: "):
        check_length(th, 1000)
    with pytest.raises(InputError, match=r"^x: length: 10 samples x 2 channel\(s\) need 0\.00016 MB"):
        check_length(RecordSize("x", 10, 2), 100)


def test_decode_functions_take_the_guard_too():
    th = _record(100, 2)
    with pytest.raises(InputError, match="length"):
        rpc3.decode_rpc3(rpc3.encode_rpc3(th), max_bytes=100)
    with pytest.raises(InputError, match="length"):
        csvio.decode_csv(csvio.encode_csv(th), max_bytes=100)


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_fifo_or_a_device_is_refused_without_reading_it(tmp_path, kind):
    """A FIFO would block the reader forever and /dev/zero or /dev/urandom never end."""
    import os
    path = tmp_path / f"target_{kind}.csv"
    if kind == "fifo":
        os.mkfifo(path)
    else:
        path.symlink_to("/dev/zero")
    with pytest.raises(InputError, match=f"{path.name}: file: is a (FIFO|device), not a regular file"):
        read_time_history(path)
