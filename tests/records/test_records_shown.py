"""Records under a temporal corruption read off the clean records: each row is the clean detection of the
frame its map names, with its own frame's labels; lost frames are no-detection records."""

import numpy as np
import pandas as pd
import pytest
from record_factory import make_records

from uavfuse.degrade import LOST, Degradation, frame_maps
from uavfuse.errors import DatasetError
from uavfuse.records.schema import validate_records
from uavfuse.records.shown import DETECTION_COLUMNS, shown_records


def clean(n=12, sequence="seq"):
    """n frames: the target at x = 10 t on every frame, detected at x = 10 t + 1 with b_uav = t / 100."""
    rows = [
        ((10.0 * t, 5.0, 4.0, 4.0), ((10.0 * t + 1, 5.0, 4.0, 4.0), t / 100, 0.5, 0.1, 0.9)) for t in range(n)
    ]
    return make_records(rows, sequence)


def test_the_offset_shows_the_lagged_frames_detection_with_this_frames_labels():
    records = clean()
    out = validate_records(
        shown_records(records, Degradation("both", "offset", 2, 0), "visible", 1, "x"), "x"
    )
    lag = 2  # severity 2: two frames
    src = np.maximum(np.arange(12) - lag, 0)
    np.testing.assert_array_equal(out["frame"], np.arange(12))
    np.testing.assert_array_equal(out["gt_x"], 10.0 * np.arange(12))  # the scene at t
    np.testing.assert_array_equal(out["box_x"], 10.0 * src + 1)  # what the lagged camera showed
    np.testing.assert_array_equal(out["b_uav"], src / 100)
    # the infrared stream is not lagged: its records are the clean ones
    pd.testing.assert_frame_equal(
        shown_records(records, Degradation("both", "offset", 2, 0), "infrared", 1, "x"), records
    )


@pytest.mark.parametrize("stride", [1, 3])
def test_a_dropout_loses_or_freezes_frames_as_its_map_says(stride):
    records = pd.concat([clean(40, "a"), clean(25, "b")], ignore_index=True)
    seed = next(
        s
        for s in range(100)
        if (frame_maps(40, "infrared", "dropout", 4, seed=s, sequence="a")["infrared"] == LOST).any()
    )
    out = shown_records(records, Degradation("infrared", "dropout", 4, seed), "infrared", stride, "x")
    for name, n in (("a", 40), ("b", 25)):
        shown = frame_maps(n, "infrared", "dropout", 4, seed=seed, sequence=name)["infrared"][::stride]
        rows = out[out.sequence == name]
        np.testing.assert_array_equal(rows["frame"], np.arange(0, n, stride))
        lost = shown == LOST
        assert not rows["detected"][lost].any() and rows["detected"][~lost].all()
        assert (rows["u"][lost] == 1).all() and np.isinf(rows["sigma2"][lost]).all()
        assert rows["box_x"][lost].isna().all() and (rows["evidence_uav"][lost] == 0).all()
        np.testing.assert_array_equal(rows["box_x"][~lost], 10.0 * shown[~lost] + 1)
    validate_records(out, "x")


def test_clean_records_that_skip_frames_are_refused_naming_the_file():
    records = clean().iloc[::2]
    with pytest.raises(DatasetError, match="clean.parquet: the clean records skip frames"):
        shown_records(records, Degradation("both", "offset", 1, 0), "visible", 1, "clean.parquet")


def test_a_per_frame_corruption_needs_the_detector():
    with pytest.raises(ValueError, match="per-frame"):
        shown_records(clean(), Degradation("visible", "haze", 1, 0), "visible", 1, "x")


def test_the_detection_columns_are_the_schemas_minus_the_frames_own():
    own = {"sequence", "frame", "gt_exist", "gt_x", "gt_y", "gt_w", "gt_h", "frame_w", "frame_h"}
    attributes = {"TC", "FM", "SV", "LI", "LR", "OV", "OC", "TC_tier"}
    assert set(DETECTION_COLUMNS) == set(clean().columns) - own - attributes
