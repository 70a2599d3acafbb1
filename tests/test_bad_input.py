"""Malformed input at the readers' layer: every file of the bad-input corpus (tests/helpers/corpus.py)
raises InputError with one line naming the file and the field; the reader's message is what a user
reads (tests/test_iterate_bad_input.py checks what iterate does with it)."""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from helpers.corpus import BASE, CORPUS, rpc_file
from ilc_drivefile.core import rpc3
from ilc_drivefile.core.files import check_against_rig, read_time_history
from ilc_drivefile.core.records import InputError, TimeHistory


def test_corpus_is_large_and_names_are_unique():
    assert len(CORPUS) == 63                     # the number docs/default_target.md and docs/tests.md give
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
    path.write_bytes(rpc_file(set_={"FRAMES": str(2**40), "CHANNELS": "1000"}))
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
        th = rpc3.decode_rpc3(rpc_file(dt))
        np.testing.assert_allclose(th.data, BASE.data, atol=np.abs(BASE.data).max() / 30000)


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
