import numpy as np
import pandas as pd
import pytest

from uavfuse.errors import DatasetError
from uavfuse.records.schema import ATTRIBUTES, COLUMNS, RECORDS_FILE, read_records, write_records

nan, inf = np.nan, np.inf


def _records() -> pd.DataFrame:
    """Three frames: detected with GT, missed with GT, detected without GT (attributes NA on one seq)."""
    data = {
        "sequence": ["a", "a", "b"],
        "frame": [0, 1, 0],
        "gt_exist": [True, True, False],
        "gt_x": [10.0, 11.0, nan],
        "gt_y": [5.0, 5.0, nan],
        "gt_w": [8.0, 8.0, nan],
        "gt_h": [6.0, 6.0, nan],
        "detected": [True, False, True],
        "box_x": [10.5, nan, 30.0],
        "box_y": [5.5, nan, 2.0],
        "box_w": [7.0, nan, 4.0],
        "box_h": [6.0, nan, 4.0],
        "objectness": [0.9, nan, 0.3],
        "confidence": [0.8, nan, 0.1],
        "evidence_uav": [18.0, 0.0, 1.0],
        "evidence_bg": [0.0, 0.0, 1.0],
        "b_uav": [0.9, 0.0, 0.25],
        "b_bg": [0.0, 0.0, 0.25],
        "u": [0.1, 1.0, 0.5],
        "sigma2": [0.01, inf, 0.2],
        "var_x": [0.5, nan, 1.0],
        "var_y": [0.4, nan, 1.0],
        "var_w": [0.3, nan, 1.0],
        "var_h": [0.2, nan, 1.0],
        "frame_w": [64, 64, 64],
        "frame_h": [48, 48, 48],
        **{flag: [True, True, None] for flag in ATTRIBUTES},
        "TC_tier": ["mid", "mid", None],
    }
    return pd.DataFrame(data)


def test_round_trip_keeps_values_and_dtypes(tmp_path):
    path = write_records(_records(), tmp_path / RECORDS_FILE)
    back = read_records(tmp_path)  # a folder reads its records.parquet
    assert list(back.columns) == list(COLUMNS)
    for col, dtype in COLUMNS.items():
        assert str(back[col].dtype) == str(pd.Series([], dtype=dtype).dtype), col
    assert back["sigma2"].iloc[1] == np.inf and np.isnan(back["box_x"].iloc[1])
    assert back["TC"].isna().tolist() == [False, False, True] and back["TC_tier"].iloc[0] == "mid"
    pd.testing.assert_frame_equal(back, read_records(path))
    assert not list(tmp_path.glob(".*tmp"))


def test_extra_columns_are_kept_after_the_schema(tmp_path):
    df = _records().assign(track_state=["det", "det", "trk"])
    back = read_records(write_records(df, tmp_path / "r.parquet"))
    assert list(back.columns) == [*COLUMNS, "track_state"]


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.drop(columns=["u", "b_bg"]), r"lack columns \['b_bg', 'u'\]"),
        (lambda d: d.assign(frame=["x", "y", "z"]), "'frame' does not hold int64"),
        (lambda d: d.assign(detected=[True, None, True]), "'detected' has missing values"),
        (lambda d: d.assign(frame=[0, 0, 0], sequence=["a", "a", "a"]), "duplicate record"),
        (lambda d: d.assign(u=[0.2, 1.0, 0.5]), "b_uav \\+ b_bg \\+ u = 1"),
        (lambda d: d.assign(evidence_bg=[-1.0, 0.0, 1.0]), "negative evidence"),
        (lambda d: d.assign(box_x=[10.5, 3.0, 30.0]), "box columns"),
        (lambda d: d.assign(gt_x=[10.0, 11.0, 1.0]), "gt columns"),
        (lambda d: d.assign(var_h=[0.2, nan, inf]), "var columns"),
        (lambda d: d.assign(sigma2=[0.01, 0.3, 0.2]), "sigma2 must be \\+inf"),
        (lambda d: d.assign(TC_tier=["mid", "extreme", None]), "TC_tier"),
    ],
)
def test_invalid_records_raise_naming_the_file(tmp_path, mutate, message):
    path = tmp_path / "bad.parquet"
    mutate(_records()).to_parquet(path, index=False)
    with pytest.raises(DatasetError, match=message) as info:
        read_records(path)
    assert "bad.parquet" in str(info.value)
    with pytest.raises(DatasetError, match=message):
        write_records(mutate(_records()), tmp_path / "never.parquet")
    assert not (tmp_path / "never.parquet").exists()


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(DatasetError, match="not found"):
        read_records(tmp_path / "none.parquet")
    (tmp_path / "junk.parquet").write_text("not parquet")
    with pytest.raises(DatasetError, match="junk.parquet: not a readable parquet"):
        read_records(tmp_path / "junk.parquet")
