"""Malformed input: every file must raise InputError with one line naming the file and the field.

The corpus is built here, byte by byte, from a valid file and a list of defects, so that each
case says what is wrong with it.  ``write_corpus(dir)`` writes it out for use with other tools.
"""
from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from ilc_drivefile.core import rpc3
from ilc_drivefile.core.files import check_against_rig, read_time_history
from ilc_drivefile.core.records import InputError, TimeHistory

_TH = TimeHistory(np.column_stack([np.sin(np.arange(600) / 9.0) * 1e3, np.cos(np.arange(600) / 5.0),
                                   np.linspace(-2, 2, 600)]),
                  256.0, ("Fx_long", "Fy_lat", "Fz_vert"), ("N", "N", "N"))


def _split(blob: bytes) -> tuple[list[tuple[str, str]], bytes]:
    """Header records (key, value) and the data body of a valid file."""
    header = rpc3.parse_header(blob)
    start = int(header["NUM_HEADER_BLOCKS"]) * 512
    return list(header.items()), blob[start:]


def _rpc(data_type: str = "FLOATING_POINT", set_: dict[str, str] | None = None, drop: tuple[str, ...] = (),
         body: bytes | None = None, cut: int | None = None, raw_records: list[bytes] | None = None) -> bytes:
    """A file derived from a valid one: keys set or dropped, data replaced, file cut to ``cut`` bytes.

    NUM_PARAMS and NUM_HEADER_BLOCKS are recomputed unless given in ``set_``.
    """
    items, good_body = _split(rpc3.encode_rpc3(_TH, data_type=data_type, date="x"))
    d = dict(items)
    for k in ("NUM_HEADER_BLOCKS", "NUM_PARAMS"):
        del d[k]
    for k in drop:
        d.pop(k, None)
    d.update(set_ or {})
    keys = [k for k in d if k not in ("FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS")]
    n = len(keys) + 3 + len(raw_records or [])
    blocks = -(-n // 4)
    first = [("FORMAT", d.get("FORMAT", "BINARY")), ("NUM_HEADER_BLOCKS", d.get("NUM_HEADER_BLOCKS", str(blocks))),
             ("NUM_PARAMS", d.get("NUM_PARAMS", str(n)))]
    if "FORMAT" not in d:
        first[0] = ("FORMAX", "BINARY")
    recs = [k.encode().ljust(32, b"\0") + v.encode().ljust(96, b"\0") for k, v in first + [(k, d[k]) for k in keys]]
    recs += raw_records or []
    blob = b"".join(recs).ljust(blocks * 512, b"\0") + (good_body if body is None else body)
    return blob if cut is None else blob[:cut]


def _float_body(bad: float, channel: int) -> bytes:
    """FLOATING_POINT data of _TH with one bad value in ``channel``."""
    _, body = _split(rpc3.encode_rpc3(_TH, data_type="FLOATING_POINT"))
    arr = np.frombuffer(body, "<f4").copy().reshape(-1, 3, 2048)
    arr[0, channel, 17] = bad
    return arr.tobytes()


_VALID = rpc3.encode_rpc3(_TH, date="x")
_DUP = b"CHANNELS".ljust(32, b"\0") + b"4".ljust(96, b"\0")
_NL = [b"A\nB".ljust(32, b"\0") + v.ljust(96, b"\0") for v in (b"1", b"2")]

# (file name, content, field expected in the error)
CORPUS: list[tuple[str, bytes, str]] = [
    # --- RPC III: truncation and sizes
    ("empty.rsp", b"", "header"),
    ("truncated_first_block.rsp", _VALID[:300], "header"),
    ("truncated_header_blocks.rsp", _VALID[:1000], "NUM_HEADER_BLOCKS"),
    ("header_only.rsp", _VALID[:int(rpc3.parse_header(_VALID)["NUM_HEADER_BLOCKS"]) * 512], "FRAMES"),
    ("truncated_data.rsp", _VALID[:-100], "FRAMES"),
    ("more_channels_than_data.rsp", _rpc(set_={"CHANNELS": "4", "DESC.CHAN_4": "x"}), "FRAMES"),
    ("huge_frames.rsp", _rpc(set_={"FRAMES": str(10**15)}), "FRAMES"),
    ("huge_frames_float_text.rsp", _rpc(set_={"FRAMES": "1e300"}), "FRAMES"),
    ("huge_channels.rsp", _rpc(set_={"CHANNELS": str(10**9)}), "CHANNELS"),
    ("huge_header_blocks.rsp", _rpc(set_={"NUM_HEADER_BLOCKS": str(10**9)}), "NUM_HEADER_BLOCKS"),
    ("num_params_exceeds_blocks.rsp", _rpc(set_={"NUM_PARAMS": "999"}), "NUM_PARAMS"),
    ("samples_beyond_frames.rsp", _rpc(set_={"SAMPLES": "100000"}), "SAMPLES"),
    # --- RPC III: missing keys
    ("missing_format.rsp", _rpc(drop=("FORMAT",)), "FORMAT"),
    ("missing_channels.rsp", _rpc(drop=("CHANNELS",)), "CHANNELS"),
    ("missing_delta_t.rsp", _rpc(drop=("DELTA_T",)), "DELTA_T"),
    ("missing_frames.rsp", _rpc(drop=("FRAMES",)), "FRAMES"),
    ("missing_pts_per_group.rsp", _rpc(drop=("PTS_PER_GROUP",)), "PTS_PER_GROUP"),
    ("missing_scale_short.rsp", _rpc("SHORT_INTEGER", drop=("SCALE.CHAN_2",)), "SCALE.CHAN_2"),
    # --- RPC III: wrong values
    ("unknown_data_type.rsp", _rpc(set_={"DATA_TYPE": "DOUBLE_PRECISION"}), "DATA_TYPE"),
    ("ascii_format.rsp", _rpc(set_={"FORMAT": "ASCII"}), "FORMAT"),
    ("matrix_file_type.rsp", _rpc(set_={"FILE_TYPE": "MATRIX"}), "FILE_TYPE"),
    ("channels_not_a_number.rsp", _rpc(set_={"CHANNELS": "three"}), "CHANNELS"),
    ("channels_zero.rsp", _rpc(set_={"CHANNELS": "0"}), "CHANNELS"),
    ("channels_fraction.rsp", _rpc(set_={"CHANNELS": "2.5"}), "CHANNELS"),
    ("pts_per_frame_zero.rsp", _rpc(set_={"PTS_PER_FRAME": "0"}), "PTS_PER_FRAME"),
    ("pts_per_group_not_multiple.rsp", _rpc(set_={"PTS_PER_GROUP": "1000"}), "PTS_PER_GROUP"),
    ("delta_t_negative.rsp", _rpc(set_={"DELTA_T": "-0.00390625"}), "DELTA_T"),
    ("delta_t_nan.rsp", _rpc(set_={"DELTA_T": "nan"}), "DELTA_T"),
    ("delta_t_text.rsp", _rpc(set_={"DELTA_T": "fast"}), "DELTA_T"),
    ("delta_t_denormal.rsp", _rpc(set_={"DELTA_T": "1e-320"}), "DELTA_T"),
    ("num_params_text.rsp", _rpc(set_={"NUM_PARAMS": "many"}), "NUM_PARAMS"),
    ("half_frames_bad.rsp", _rpc(set_={"HALF_FRAMES": "7"}), "HALF_FRAMES"),
    ("scale_zero.rsp", _rpc("SHORT_INTEGER", set_={"SCALE.CHAN_1": "0"}), "SCALE.CHAN_1"),
    ("scale_infinite.rsp", _rpc("SHORT_INTEGER", set_={"SCALE.CHAN_3": "1e999"}), "SCALE.CHAN_3"),
    ("duplicate_key_conflict.rsp", _rpc(raw_records=[_DUP]), "CHANNELS"),
    ("control_characters_in_key.rsp", _rpc(raw_records=_NL), "A\\nB"),
    ("nan_value.rsp", _rpc(body=_float_body(np.nan, 0)), "DESC.CHAN_1"),
    ("inf_value.rsp", _rpc(body=_float_body(np.inf, 2)), "DESC.CHAN_3"),
    ("csv_text_named_rsp.rsp", ("time,x\n" + "0,1\n" * 200).encode(), "FORMAT"),
    # --- CSV
    ("empty.csv", b"", "header"),
    ("blank_lines_only.csv", b"\n\n  \n", "header"),
    ("header_only.csv", b"time [s],x [N]\n", "data"),
    ("one_row.csv", b"time [s],x [N]\n0,1\n", "data"),
    ("ragged_row.csv", b"time,x,y\n0,1,2\n0.01,3\n0.02,4,5\n", "line 3"),
    ("too_many_values.csv", b"time,x\n0,1\n0.01,3,4\n", "line 3"),
    ("not_a_number.csv", b"time,x\n0,1\n0.01,abc\n0.02,2\n", "line 3 column 'x'"),
    ("empty_value.csv", b"time,x\n0,1\n0.01,\n0.02,2\n", "line 3 column 'x'"),
    ("nan_value.csv", b"time,x\n0,1\n0.01,nan\n0.02,2\n", "line 3 column 'x'"),
    ("inf_value.csv", b"time,x\n0,1\n0.01,-inf\n0.02,2\n", "line 3 column 'x'"),
    ("nonuniform_time.csv", b"time,x\n0,1\n0.01,2\n0.025,3\n0.03,4\n0.04,5\n", "time"),
    ("decreasing_time.csv", b"time,x\n0,1\n0.02,2\n0.01,3\n", "time"),
    ("repeated_time.csv", b"time,x\n0,1\n0.01,2\n0.01,3\n", "time"),
    ("time_not_a_number.csv", b"time,x\n0,1\nlater,2\n0.02,3\n", "line 3 column 'time'"),
    ("unknown_time_unit.csv", b"time [h],x\n0,1\n1,2\n", "time"),
    ("only_time_column.csv", b"time\n0\n0.01\n", "header"),
    ("unnamed_column.csv", b"time,,y\n0,1,2\n0.01,3,4\n", "header"),
    ("units_line_wrong_length.csv", b"time,x,y\ns,N\n0,1,2\n0.01,3,4\n", "units"),
    ("conflicting_units.csv", b"time [s],x [N]\ns,kN\n0,1\n0.01,2\n", "units of 'x'"),
    ("no_time_no_rate.csv", b"x,y\n1,2\n3,4\n", "sample_rate"),
    ("not_utf8.csv", b"time,x\n0,1\n0.01,\xff\xfe\n", "encoding"),
    ("binary_nul.csv", b"time,x\n0,1\x00\x00\n0.01,2\n", "encoding"),
    ("unterminated_quote.csv", b'time,x\n0,1\n0.01,"2\n', "line"),
    # --- dispatch
    ("unknown_extension.xyz", b"whatever", "file"),
]


def write_corpus(directory: str | Path) -> list[Path]:
    """Write the corpus files into ``directory`` (for trying other readers on them)."""
    out = []
    for name, content, _ in CORPUS:
        p = Path(directory) / name
        p.write_bytes(content)
        out.append(p)
    return out


def test_corpus_is_large_and_names_are_unique():
    assert len(CORPUS) == 63                     # the number docs/default_target.md and the README give
    assert len({name for name, _, _ in CORPUS}) == len(CORPUS)


@pytest.mark.parametrize("name,content,field", CORPUS, ids=[c[0] for c in CORPUS])
def test_bad_file_raises_one_line_input_error(tmp_path, name, content, field):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_time_history(path)
    exc = err.value
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg
    assert exc.source == str(path) and msg.startswith(f"{path}: ")
    assert exc.field.startswith(field), f"expected field {field!r}, got: {msg}"
    assert len(msg) < 400


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"nope\.rsp: file: "):
        read_time_history(tmp_path / "nope.rsp")


def test_huge_declared_size_does_not_allocate(tmp_path):
    path = tmp_path / "huge.rsp"
    path.write_bytes(_rpc(set_={"FRAMES": str(2**40), "CHANNELS": "1000"}))
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match="FRAMES: file truncated"):
            read_time_history(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 5_000_000


def test_valid_variants_of_the_corpus_base_are_read(tmp_path):
    """The builder itself makes readable files when nothing is broken."""
    for dt in ("FLOATING_POINT", "SHORT_INTEGER"):
        th = rpc3.decode_rpc3(_rpc(dt))
        np.testing.assert_allclose(th.data, _TH.data, atol=np.abs(_TH.data).max() / 30000)


# ---------------------------------------------------------------------------------------------
# check_against_rig
# ---------------------------------------------------------------------------------------------
RIG = ("Fz_vert", "Fx_long", "Fy_lat")


def _target(names=("Fx_long", "Fy_lat", "Fz_vert"), rate=256.0) -> TimeHistory:
    data = np.arange(30, dtype=float).reshape(10, 3)
    return TimeHistory(data, rate, names, ("N", "kN", "mm"), source="target.rsp")


def test_rig_reorders_by_name():
    out = check_against_rig(_target(), RIG, 256.0)
    assert out.channel_names == RIG and out.units == ("mm", "N", "kN")
    np.testing.assert_array_equal(out.data[:, 0], _target().data[:, 2])
    assert out.source == "target.rsp"


def test_rig_explicit_mapping():
    th = _target(names=("long", "lat", "vert"))
    out = check_against_rig(th, RIG, 256.0, mapping={"long": "Fx_long", "lat": "Fy_lat", "vert": "Fz_vert"})
    np.testing.assert_array_equal(out.data, th.data[:, [2, 0, 1]])


@pytest.mark.parametrize("kwargs,field,text", [
    (dict(channel_names=RIG[:2], sample_rate=256.0), "channels", "3 target channel(s) for 2 rig"),
    (dict(channel_names=RIG + ("Mz",), sample_rate=256.0), "channels", "'Mz' not in the target"),
    (dict(channel_names=("a", "b", "c"), sample_rate=256.0), "channels", "give a mapping"),
    (dict(channel_names=RIG, sample_rate=200.0), "sample_rate", "256 Hz, the rig runs at 200 Hz"),
    (dict(channel_names=RIG, sample_rate=256.0, mapping={"nope": "Fx_long"}), "channels", "'nope'"),
    (dict(channel_names=RIG, sample_rate=256.0, mapping={"Fy_lat": "Fx_long"}), "channels", "more than one"),
    (dict(channel_names=("Fx_long", "Fx_long", "Fy_lat"), sample_rate=256.0), "channels", "not unique"),
])
def test_rig_mismatch_names_file_and_field(kwargs, field, text):
    with pytest.raises(InputError) as err:
        check_against_rig(_target(), **kwargs)
    msg = str(err.value)
    assert msg.startswith(f"target.rsp: {field}: ") and "\n" not in msg
    assert text in msg
