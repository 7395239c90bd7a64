"""Attribute sidecar (CSV) and Anti-UAV410-style att files: round trip, lookup, precedence, errors."""

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from video_factory import write_sequence

import uavfuse.data.attributes as attributes
from uavfuse.data import (
    ATTRIBUTE_FLAGS,
    TC_TIERS,
    AntiUAVDataset,
    DatasetError,
    read_att_file,
    read_attributes_sidecar,
    write_attributes_sidecar,
)

HEADER = "sequence,TC,FM,SV,LI,LR,OV,OC,TC_tier"


def _row(tc=False, tier=None, **flags):
    row = {flag: flags.get(flag, False) for flag in ATTRIBUTE_FLAGS}
    row["TC"] = tc
    if tier is not None:
        row["TC_tier"] = tier
    return row


def test_constants_are_the_agreed_ones():
    assert ATTRIBUTE_FLAGS == ("TC", "FM", "SV", "LI", "LR", "OV", "OC")
    assert TC_TIERS == ("easy", "mid", "hard")


def test_sidecar_written_format_and_read_back(tmp_path):
    path = tmp_path / "attributes.csv"
    rows = {
        "seq_b": _row(tc=1, tier="hard", FM=np.bool_(True), OC=1),
        "seq_a": _row(LI=True, SV=np.int64(1)),
        "seq_c": _row(tc=True),  # TC without a tier: tier not annotated
    }
    write_attributes_sidecar(path, rows)
    assert path.read_text() == (
        f"{HEADER}\nseq_a,0,0,1,1,0,0,0,\nseq_b,1,1,0,0,0,0,1,hard\nseq_c,1,0,0,0,0,0,0,\n"
    )
    assert [p.name for p in tmp_path.iterdir()] == ["attributes.csv"]  # no temp file left
    got = read_attributes_sidecar(path)
    assert got["seq_b"] == _row(tc=True, tier="hard", FM=True, OC=True)
    assert got["seq_a"]["SV"] is True and got["seq_a"]["TC_tier"] is None
    assert got["seq_c"]["TC"] is True and got["seq_c"]["TC_tier"] is None
    assert all(type(v) is bool for attrs in got.values() for k, v in attrs.items() if k != "TC_tier")


@settings(max_examples=30, deadline=None)
@given(
    st.dictionaries(
        st.text(alphabet='abcXYZ019_-,."', min_size=1, max_size=12),
        st.tuples(st.lists(st.booleans(), min_size=7, max_size=7), st.sampled_from((None, *TC_TIERS))),
        max_size=8,
    )
)
def test_sidecar_round_trip_property(tmp_path_factory, spec):
    rows = {}
    for name, (flags, tier) in spec.items():
        row = dict(zip(ATTRIBUTE_FLAGS, flags, strict=True))
        row["TC_tier"] = tier if row["TC"] else None
        rows[name] = row
    path = tmp_path_factory.mktemp("side") / "attributes.csv"
    write_attributes_sidecar(path, rows)
    assert read_attributes_sidecar(path) == rows


def test_atomic_write_keeps_the_old_sidecar_when_interrupted(tmp_path, monkeypatch):
    path = tmp_path / "attributes.csv"
    write_attributes_sidecar(path, {"old": _row()})
    before = path.read_text()

    def crash(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(attributes.os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        write_attributes_sidecar(path, {"new": _row(tc=True, tier="easy")})
    assert path.read_text() == before and os.listdir(tmp_path) == ["attributes.csv"]


@pytest.mark.parametrize(
    ("rows", "message"),
    [
        ({"s": {**_row(), "XX": 1}}, "unknown keys ['XX']"),
        ({"s": {k: v for k, v in _row().items() if k != "LR"}}, "missing flags ['LR']"),
        ({"s": _row(FM=2)}, "FM: must be a bool or 0/1, got 2"),
        ({"s": _row(FM="1")}, "FM: must be a bool or 0/1"),
        ({"s": _row(tier="mid")}, "TC_tier 'mid' given but TC is not 1"),
        ({"s": _row(tc=True, tier="extreme")}, "TC_tier 'extreme' is not one of easy, mid, hard"),
        ({" s": _row()}, "invalid sequence name ' s'"),
    ],
)
def test_writing_invalid_rows_fails_before_touching_the_file(tmp_path, rows, message):
    path = tmp_path / "attributes.csv"
    with pytest.raises(DatasetError) as info:
        write_attributes_sidecar(path, rows)
    assert str(path) in str(info.value) and message in str(info.value)
    assert not path.exists()


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        ("", 1, "empty file"),
        ("sequence,TC,FM\n", 1, "must have exactly the columns"),
        (f"{HEADER},extra\n", 1, "must have exactly the columns"),
        (f"{HEADER}\na,1,0,0,0,0,0,0,mid\n\nb,0,0,2,0,0,0,0,\n", 4, "SV must be 0 or 1, got '2'"),
        (f"{HEADER}\na,true,0,0,0,0,0,0,\n", 2, "TC must be 0 or 1, got 'true'"),
        (f"{HEADER}\na,0,0,0,0,0,0,0,mid\n", 2, "TC_tier 'mid' given but TC is not 1"),
        (f"{HEADER}\na,1,0,0,0,0,0,0,medium\n", 2, "TC_tier 'medium' is not one of"),
        (f"{HEADER}\na,1,0,0,0,0,0,0,easy\na,0,0,0,0,0,0,0,\n", 3, "sequence 'a' is listed twice"),
        (f"{HEADER}\na,1,0,0,0,0,0\n", 2, "7 fields, the header has 9"),
        (f"{HEADER}\n,1,0,0,0,0,0,0,easy\n", 2, "empty sequence name"),
    ],
)
def test_malformed_sidecar_names_file_and_line(tmp_path, text, line, message):
    path = tmp_path / "attributes.csv"
    path.write_text(text)
    with pytest.raises(DatasetError) as info:
        read_attributes_sidecar(path)
    assert f"{path}, line {line}: " in str(info.value) and message in str(info.value)


def test_sidecar_accepts_any_column_order_and_spaces(tmp_path):
    path = tmp_path / "attributes.csv"
    path.write_text("TC_tier, sequence,OC,OV,LR,LI,SV,FM,TC\n mid , s1 ,1,0,0,0,0,0,1\n")
    assert read_attributes_sidecar(path) == {"s1": _row(tc=True, tier="mid", OC=True)}


def test_att_file_antiuav410_and_own_order(tmp_path):
    # Anti-UAV410 toolkit order: TC, OV, SV, FM, OC, DBC, TS, SS, MS, NS
    one_line = tmp_path / "a.txt"
    one_line.write_text("1,0,1,1,0,1,0,1,0,0\n")
    expected = {"TC": True, "FM": True, "SV": True, "LI": None, "LR": None, "OV": False, "OC": False}
    assert read_att_file(one_line) == {**expected, "TC_tier": None}
    per_line = tmp_path / "b.txt"
    per_line.write_text("0\n1\n0\n0\n1.0\n0\n0\n0\n1\n0\n")
    assert read_att_file(per_line) == {**_row(OV=True, OC=True), "LI": None, "LR": None, "TC_tier": None}
    ours = tmp_path / "c.txt"
    ours.write_text("0 1 0 1 1 0 0\n")  # ATTRIBUTE_FLAGS order: TC FM SV LI LR OV OC
    assert read_att_file(ours) == {**_row(FM=True, LI=True, LR=True), "TC_tier": None}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1 0 1\n0 2 0 0 0 0 0\n", "line 2: attribute value '2' is not 0 or 1"),
        ("1 0 yes 0 0 0 0 0 0 0\n", "line 1: attribute value 'yes'"),
        ("1 0 1 0 0\n0 0 0\n", "line 2: found 8 attribute values, expected 10"),
        ("", "line 1: found 0 attribute values"),
    ],
)
def test_malformed_att_file_names_file_and_line(tmp_path, text, message):
    path = tmp_path / "seq.txt"
    path.write_text(text)
    with pytest.raises(DatasetError) as info:
        read_att_file(path)
    assert str(path) in str(info.value) and message in str(info.value)


def test_sequence_attributes_lookup_and_precedence(tmp_path):
    for name in ("in_csv", "in_both", "in_att", "unlisted"):
        write_sequence(tmp_path, "val", name, n=2)
    write_attributes_sidecar(
        tmp_path / "attributes.csv",
        {"in_csv": _row(tc=True, tier="mid"), "in_both": _row(OC=True), "elsewhere": _row()},
    )
    (tmp_path / "att").mkdir()
    (tmp_path / "att" / "in_both.txt").write_text("1 1 1 1 1 1 1 1 1 1")
    (tmp_path / "att" / "in_att.txt").write_text("0 0 0 1 0 0 0 0 0 0")
    ds = AntiUAVDataset(tmp_path, "val")
    assert ds["in_csv"].attributes == _row(tc=True, tier="mid")
    assert ds["in_both"].attributes == {**_row(OC=True), "TC_tier": None}  # the CSV row wins
    assert ds["in_att"].attributes == {**_row(FM=True), "LI": None, "LR": None, "TC_tier": None}
    assert ds["unlisted"].attributes is None
    ds["in_csv"].attributes["TC"] = False  # a copy: the cached value is unchanged
    assert ds["in_csv"].attributes["TC"] is True
    ds.validate()


def test_malformed_sidecar_surfaces_on_access_and_validate(tmp_path):
    write_sequence(tmp_path, "train", "s", n=2)
    (tmp_path / "attributes.csv").write_text(f"{HEADER}\ns,1,0,0,0,0,0,0,lukewarm\n")
    ds = AntiUAVDataset(tmp_path, "train")
    for trigger in (lambda: ds["s"].attributes, ds.validate):
        with pytest.raises(DatasetError, match=r"attributes.csv, line 2: TC_tier 'lukewarm'"):
            trigger()
