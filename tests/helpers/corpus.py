"""The bad-input corpus: malformed target files built byte by byte from a valid one and a list of
defects, so that each case says what is wrong with it (``CORPUS``: file name, content, the field
the error must name). tests/test_bad_input.py runs it through the readers, tests/test_iterate_bad_input.py
through iterate; ``write_corpus(dir)`` writes it out for use with other tools.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ilc_drivefile.core import rpc3
from ilc_drivefile.core.records import TimeHistory

BASE = TimeHistory(np.column_stack([np.sin(np.arange(600) / 9.0) * 1e3, np.cos(np.arange(600) / 5.0),
                                   np.linspace(-2, 2, 600)]),
                  256.0, ("Fx_long", "Fy_lat", "Fz_vert"), ("N", "N", "N"))


def _split(blob: bytes) -> tuple[list[tuple[str, str]], bytes]:
    """Header records (key, value) and the data body of a valid file."""
    header = rpc3.parse_header(blob)
    start = int(header["NUM_HEADER_BLOCKS"]) * 512
    return list(header.items()), blob[start:]


def rpc_file(data_type: str = "FLOATING_POINT", set_: dict[str, str] | None = None, drop: tuple[str, ...] = (),
         body: bytes | None = None, cut: int | None = None, raw_records: list[bytes] | None = None) -> bytes:
    """A file derived from a valid one: keys set or dropped, data replaced, file cut to ``cut`` bytes.

    NUM_PARAMS and NUM_HEADER_BLOCKS are recomputed unless given in ``set_``.
    """
    items, good_body = _split(rpc3.encode_rpc3(BASE, data_type=data_type, date="x"))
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
    """FLOATING_POINT data of BASE with one bad value in ``channel``."""
    _, body = _split(rpc3.encode_rpc3(BASE, data_type="FLOATING_POINT"))
    arr = np.frombuffer(body, "<f4").copy().reshape(-1, 3, 2048)
    arr[0, channel, 17] = bad
    return arr.tobytes()


_VALID = rpc3.encode_rpc3(BASE, date="x")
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
    ("more_channels_than_data.rsp", rpc_file(set_={"CHANNELS": "4", "DESC.CHAN_4": "x"}), "FRAMES"),
    ("huge_frames.rsp", rpc_file(set_={"FRAMES": str(10**15)}), "FRAMES"),
    ("huge_frames_float_text.rsp", rpc_file(set_={"FRAMES": "1e300"}), "FRAMES"),
    ("huge_channels.rsp", rpc_file(set_={"CHANNELS": str(10**9)}), "CHANNELS"),
    ("huge_header_blocks.rsp", rpc_file(set_={"NUM_HEADER_BLOCKS": str(10**9)}), "NUM_HEADER_BLOCKS"),
    ("num_params_exceeds_blocks.rsp", rpc_file(set_={"NUM_PARAMS": "999"}), "NUM_PARAMS"),
    ("samples_beyond_frames.rsp", rpc_file(set_={"SAMPLES": "100000"}), "SAMPLES"),
    # --- RPC III: missing keys
    ("missing_format.rsp", rpc_file(drop=("FORMAT",)), "FORMAT"),
    ("missing_channels.rsp", rpc_file(drop=("CHANNELS",)), "CHANNELS"),
    ("missing_delta_t.rsp", rpc_file(drop=("DELTA_T",)), "DELTA_T"),
    ("missing_frames.rsp", rpc_file(drop=("FRAMES",)), "FRAMES"),
    ("missing_pts_per_group.rsp", rpc_file(drop=("PTS_PER_GROUP",)), "PTS_PER_GROUP"),
    ("missing_scale_short.rsp", rpc_file("SHORT_INTEGER", drop=("SCALE.CHAN_2",)), "SCALE.CHAN_2"),
    # --- RPC III: wrong values
    ("unknown_data_type.rsp", rpc_file(set_={"DATA_TYPE": "DOUBLE_PRECISION"}), "DATA_TYPE"),
    ("ascii_format.rsp", rpc_file(set_={"FORMAT": "ASCII"}), "FORMAT"),
    ("matrix_file_type.rsp", rpc_file(set_={"FILE_TYPE": "MATRIX"}), "FILE_TYPE"),
    ("channels_not_a_number.rsp", rpc_file(set_={"CHANNELS": "three"}), "CHANNELS"),
    ("channels_zero.rsp", rpc_file(set_={"CHANNELS": "0"}), "CHANNELS"),
    ("channels_fraction.rsp", rpc_file(set_={"CHANNELS": "2.5"}), "CHANNELS"),
    ("pts_per_frame_zero.rsp", rpc_file(set_={"PTS_PER_FRAME": "0"}), "PTS_PER_FRAME"),
    ("pts_per_group_not_multiple.rsp", rpc_file(set_={"PTS_PER_GROUP": "1000"}), "PTS_PER_GROUP"),
    ("delta_t_negative.rsp", rpc_file(set_={"DELTA_T": "-0.00390625"}), "DELTA_T"),
    ("delta_t_nan.rsp", rpc_file(set_={"DELTA_T": "nan"}), "DELTA_T"),
    ("delta_t_text.rsp", rpc_file(set_={"DELTA_T": "fast"}), "DELTA_T"),
    ("delta_t_denormal.rsp", rpc_file(set_={"DELTA_T": "1e-320"}), "DELTA_T"),
    ("num_params_text.rsp", rpc_file(set_={"NUM_PARAMS": "many"}), "NUM_PARAMS"),
    ("half_frames_bad.rsp", rpc_file(set_={"HALF_FRAMES": "7"}), "HALF_FRAMES"),
    ("scale_zero.rsp", rpc_file("SHORT_INTEGER", set_={"SCALE.CHAN_1": "0"}), "SCALE.CHAN_1"),
    ("scale_infinite.rsp", rpc_file("SHORT_INTEGER", set_={"SCALE.CHAN_3": "1e999"}), "SCALE.CHAN_3"),
    ("duplicate_key_conflict.rsp", rpc_file(raw_records=[_DUP]), "CHANNELS"),
    ("control_characters_in_key.rsp", rpc_file(raw_records=_NL), "A\\nB"),
    ("nan_value.rsp", rpc_file(body=_float_body(np.nan, 0)), "DESC.CHAN_1"),
    ("inf_value.rsp", rpc_file(body=_float_body(np.inf, 2)), "DESC.CHAN_3"),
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
