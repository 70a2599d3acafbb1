"""The streaming readers and writers give what the former whole-file ones gave, chunk boundaries included.

``_legacy_rpc3_data`` and ``_legacy_decode_csv`` are the former readers (before streaming), kept
here as references: generated files must read to the same arrays.
"""
from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ilc_drivefile.core import csv_lines, csvio, rpc3, rpc3_write
from ilc_drivefile.core.csv_parse import split_name_unit
from ilc_drivefile.core.files import read_time_history, write_time_history
from ilc_drivefile.core.records import InputError, TimeHistory
from ilc_drivefile.core.rpc3_header import header_float, header_int, parse_header


# ---------------------------------------------------------------------------------------------
# the former readers
# ---------------------------------------------------------------------------------------------
def _legacy_rpc3_data(buf: bytes) -> np.ndarray:
    """The former RPC III data decoding: whole file in memory, all groups at once."""
    h = parse_header(buf)
    dtype = np.dtype((">" if h["FORMAT"].upper() == "BINARY_IEEE_BIG_END" else "<")
                     + {"SHORT_INTEGER": "i2", "FLOATING_POINT": "f4"}[h.get("DATA_TYPE", "SHORT_INTEGER")])
    channels, ppf, ppg = header_int("", "CHANNELS", h), header_int("", "PTS_PER_FRAME", h), header_int("", "PTS_PER_GROUP", h)
    points = header_int("", "FRAMES", h) * ppf
    samples = header_int("", "SAMPLES", h, default=points)
    start = header_int("", "NUM_HEADER_BLOCKS", h) * 512
    groups, rest = divmod(points, ppg)
    full = (groups + (rest > 0)) * ppg * channels * dtype.itemsize
    sizes = [ppg] * (groups + (rest > 0)) if len(buf) - start >= full else [ppg] * groups + ([rest] if rest else [])
    raw = np.frombuffer(buf, dtype=dtype, count=sum(sizes) * channels, offset=start)
    data = np.empty((sum(sizes), channels))
    pos = row = 0
    for size in sizes:
        data[row:row + size] = raw[pos:pos + size * channels].reshape(channels, size).T
        pos += size * channels
        row += size
    data = data[:samples]
    if h.get("DATA_TYPE", "SHORT_INTEGER") == "SHORT_INTEGER":
        data *= [header_float("", f"SCALE.CHAN_{n}", h) for n in range(1, channels + 1)]
    return data


def _legacy_decode_csv(text: str, sample_rate: float | None = None) -> tuple[np.ndarray, float]:
    """The former CSV reader's values and rate: csv module over the whole text (InputError: ValueError)."""
    stream = io.StringIO(text, newline="")
    header_text = next((ln for ln in stream if ln.strip() and not ln.strip().startswith("#")), None)
    if header_text is None:
        raise ValueError("header")
    counts = {d: header_text.count(d) for d in (",", ";", "\t")}
    delimiter = max(counts, key=lambda d: counts[d]) if any(counts.values()) else ","
    stream.seek(0)
    header, units_row, rows = None, None, []
    for row in csv.reader(stream, delimiter=delimiter, skipinitialspace=True, strict=True):
        cells = [c.strip() for c in row]
        if not any(cells) or (header is None and cells[0].startswith("#")):
            continue
        if header is None:
            header = cells
        elif units_row is None and not rows and not any(_is_float(c) for c in cells):
            units_row = cells
        else:
            rows.append(cells)
    names = [split_name_unit(f)[0] for f in header]
    units = [split_name_unit(f)[1] for f in header]
    if units_row is not None:
        if len(units_row) != len(names):
            raise ValueError("units")
        units = [u or r.strip("[]").strip() for u, r in zip(units, units_row)]
    if not all(names) or len(rows) < 2 or any(len(r) != len(names) for r in rows):
        raise ValueError("shape")
    values = np.array([[float(c) for c in r] for r in rows])
    if not np.isfinite(values).all():
        raise ValueError("non-finite")
    if names[0].lower() not in ("time", "t"):
        return values, float(sample_rate)
    t = values[:, 0] * {"": 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3}[units[0].lower()]   # KeyError: unknown unit
    k = np.arange(t.size, dtype=np.float64)
    km = k - k.mean()
    dt = float(np.dot(km, t - t.mean()) / np.dot(km, km))
    return values[:, 1:], 1.0 / dt


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def make_th(n: int, channels: int = 3, rate: float = 256.0, seed: int = 0) -> TimeHistory:
    rng = np.random.default_rng(seed)
    data = rng.normal(size=(n, channels)) * np.logspace(-3, 4, channels)
    return TimeHistory(data, rate, tuple(f"c{i}" for i in range(channels)), ("N",) * channels, source="gen")


@pytest.fixture()
def small_chunks(monkeypatch):
    """Chunks of a few groups / a few hundred bytes, so that every boundary case is crossed."""
    monkeypatch.setattr(rpc3, "CHUNK_BYTES", 3000)
    monkeypatch.setattr(rpc3_write, "CHUNK_BYTES", 700)
    monkeypatch.setattr(csv_lines, "READ_BYTES", 257)


# ---------------------------------------------------------------------------------------------
# RPC III
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("data_type", ["FLOATING_POINT", "SHORT_INTEGER"])
@pytest.mark.parametrize("n,ppf,ppg", [(2, 256, 2048), (1000, 16, 64), (4096, 256, 2048), (4097, 32, 128),
                                       (777, 7, 49)])
def test_rpc3_stream_reads_what_the_former_reader_read(tmp_path, small_chunks, data_type, n, ppf, ppg):
    th = make_th(n, channels=4)
    path = tmp_path / "x.rsp"
    write_time_history(path, th, data_type=data_type, pts_per_frame=ppf, pts_per_group=ppg)
    blob = path.read_bytes()
    assert blob == rpc3.encode_rpc3(th, data_type=data_type, pts_per_frame=ppf, pts_per_group=ppg,
                                    date=rpc3.parse_header(blob)["DATE"])     # streamed == in memory
    legacy = _legacy_rpc3_data(blob)
    np.testing.assert_array_equal(read_time_history(path).data, legacy)
    np.testing.assert_array_equal(rpc3.decode_rpc3(blob).data, legacy)


def test_rpc3_short_last_group_big_endian_without_samples(tmp_path, small_chunks):
    """A file of another writer: big endian, last group stored short, no SAMPLES key."""
    th = make_th(640, channels=3)
    blob = rpc3.encode_rpc3(th, data_type="FLOATING_POINT", pts_per_frame=64, pts_per_group=256, date="x")
    h = parse_header(blob)
    start = int(h["NUM_HEADER_BLOCKS"]) * 512
    groups = np.frombuffer(blob[start:], "<f4").reshape(3, 3, 256)
    body = groups[:2].astype(">f4").tobytes() + groups[2, :, :128].astype(">f4").tobytes()
    head = blob[:start].replace(b"BINARY_IEEE_LITTLE_END", b"BINARY_IEEE_BIG_END\0\0\0")
    head = head.replace(b"SAMPLES\0", b"XAMPLES\0")           # hide the key: length from FRAMES
    other = head + body
    path = tmp_path / "be.rsp"
    path.write_bytes(other)
    back = read_time_history(path)
    assert back.num_samples == 640
    np.testing.assert_array_equal(back.data, _legacy_rpc3_data(other))
    np.testing.assert_array_equal(back.data, th.data.astype(np.float32))


def test_rpc3_non_finite_found_in_a_later_chunk(tmp_path, small_chunks):
    th = make_th(5000, channels=2)
    blob = bytearray(rpc3.encode_rpc3(th, pts_per_frame=64, pts_per_group=128))
    start = int(parse_header(bytes(blob))["NUM_HEADER_BLOCKS"]) * 512
    # sample 4100 of channel 2: group 32, second channel block, point 4
    at = start + (32 * 2 * 128 + 128 + 4) * 4
    blob[at:at + 4] = np.float32(np.inf).tobytes()
    (tmp_path / "inf.rsp").write_bytes(bytes(blob))
    with pytest.raises(InputError, match=r"DESC\.CHAN_2: channel 'c1' has a non-finite value inf at sample 4100$"):
        read_time_history(tmp_path / "inf.rsp")


# ---------------------------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("time_column", [True, False])
@pytest.mark.parametrize("n", [2, 3, 50, 1234])
def test_csv_stream_reads_what_the_former_reader_read(tmp_path, small_chunks, time_column, n):
    th = make_th(n, channels=3, rate=204.8)
    path = tmp_path / "x.csv"
    write_time_history(path, th, time_column=time_column)
    text = path.read_text()
    assert text == csvio.encode_csv(th, time_column=time_column)               # streamed == in memory
    legacy, legacy_rate = _legacy_decode_csv(text, None if time_column else 204.8)
    back = read_time_history(path, sample_rate=None if time_column else 204.8)
    np.testing.assert_array_equal(back.data, legacy)
    np.testing.assert_array_equal(back.data, th.data)
    assert back.sample_rate == 204.8 and math.isclose(legacy_rate, 204.8, rel_tol=1e-9)
    assert back.data.flags.c_contiguous


def test_csv_blocks_with_blank_lines_comments_crlf_and_quotes(tmp_path, small_chunks):
    """Blocks that numpy's parser refuses go through the careful parser: same numbers, right lines."""
    th = make_th(300, channels=2, rate=100.0)
    lines = csvio.encode_csv(th).splitlines()
    lines[50] = f'"{lines[50].split(",")[0]}",{",".join(lines[50].split(",")[1:])}'   # quoted time
    lines.insert(120, "")
    lines.insert(200, " , , ")                                                # all-empty cells: skipped
    text = "# logger export\r\n" + "\r\n".join(lines) + "\r\n"
    path = tmp_path / "mixed.csv"
    path.write_bytes(text.encode())
    back = read_time_history(path)
    np.testing.assert_array_equal(back.data, th.data)
    np.testing.assert_array_equal(back.data, _legacy_decode_csv(text)[0])
    bad = text.splitlines()
    bad[260] = bad[260].rsplit(",", 1)[0] + ",oops"
    path.write_text("\n".join(bad) + "\n")
    with pytest.raises(InputError, match=r": line 261 column 'c1': not a number: 'oops'$"):
        read_time_history(path)


def test_csv_time_errors_name_the_line_after_blank_lines(tmp_path, small_chunks):
    rows = [f"{i / 100!r},{i}" for i in range(400)]
    rows[300] = "3.5,300"                                                   # out of order
    path = tmp_path / "t.csv"
    path.write_text("time,x\n" + "\n".join(rows[:100]) + "\n\n\n" + "\n".join(rows[100:]) + "\n")
    # row 300 is on line 1 (header) + 300 + 1 + 2 blank lines = 304
    with pytest.raises(InputError, match=r"time: not increasing at line 305 \(3\.5 then 3\.01\)$"):
        read_time_history(path)


_ALPHABET = list("0123456789.,-e\n ") + ["nan", "1e999", "\n\n"]
_NUMBER = st.one_of(st.floats(allow_nan=False, allow_infinity=False).map(repr), st.integers(-99, 99).map(str))
_ODD = st.sampled_from(["", " ", "1e", "--1", "nan", "inf", "1_0", "+.5", " 7 ", "0x1", "1.5.2", "e", "1,2"])
_ROWS = st.tuples(st.lists(st.tuples(st.integers(0, 4), _NUMBER, _NUMBER), min_size=0, max_size=30),
                  st.none() | st.tuples(st.integers(0, 29), st.integers(0, 1), _ODD))


def _structured(spec: tuple[list[tuple[int, str, str]], tuple[int, int, str] | None]) -> str:
    """Rows ``k/100,a,b`` (a blank line before some), and at most one odd cell put in."""
    rows, odd = spec
    lines = [[f"{k / 100!r}", a, b] for k, (_, a, b) in enumerate(rows)]
    if odd is not None and lines:
        lines[odd[0] % len(lines)][1 + odd[1]] = odd[2]
    return "".join(("\n" if blank == 0 else "") + ",".join(cells) + "\n" for (blank, _, _), cells in zip(rows, lines))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(st.lists(st.sampled_from(_ALPHABET), max_size=120).map("".join), _ROWS.map(_structured)))
def test_csv_differential_against_the_former_reader(small_chunks, body):
    """Random comma-separated text: the new reader accepts exactly what the former accepted, with
    the same numbers, or both refuse it."""
    text = "t,x,y\n" + body
    try:
        legacy, _ = _legacy_decode_csv(text)
        legacy_ok = True
    except (ValueError, KeyError, ZeroDivisionError, csv.Error):
        legacy_ok = False
    try:
        back = csvio.decode_csv(text)
    except InputError as exc:
        assert "\n" not in str(exc)
        back = None
    if back is None:
        # the reference above leaves out the former reader's checks of the time column
        if legacy_ok:
            with pytest.raises(InputError, match=r"^<text>: time: "):
                csvio.decode_csv(text)
    else:
        assert legacy_ok
        np.testing.assert_array_equal(back.data, legacy)
