"""Label-file parsing: exact read-back, absent encodings, and every malformed-label error."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.data.labels import read_labels
from uavfuse.errors import DatasetError


def _write(tmp_path, data, name="infrared.json"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def test_boxes_and_exist_read_back_exactly_with_all_absent_encodings(tmp_path):
    labels = {
        "exist": [1, 0, 0, 0, 1, True, False],
        "gt_rect": [[10, 20, 5, 4], [], [0, 0, 0, 0], [0], [-3, 7, 0, 2], [1.5, 2, 3, 4], [9, 9, 9, 9]],
        "extra": "ignored",
    }
    exist, boxes = read_labels(_write(tmp_path, labels))
    assert exist.dtype == bool and exist.tolist() == [True, False, False, False, True, True, False]
    assert boxes.dtype == np.float64 and boxes.shape == (7, 4)
    nan = [np.nan] * 4
    expected = np.array([[10, 20, 5, 4], nan, nan, nan, [-3, 7, 0, 2], [1.5, 2, 3, 4], nan])
    np.testing.assert_array_equal(boxes, expected)  # NaN == NaN in assert_array_equal


def test_no_present_frame_and_empty_file(tmp_path):
    exist, boxes = read_labels(_write(tmp_path, {"exist": [0, 0], "gt_rect": [[], [0]]}))
    assert not exist.any() and np.isnan(boxes).all() and boxes.shape == (2, 4)
    exist, boxes = read_labels(_write(tmp_path, {"exist": [], "gt_rect": []}))
    assert exist.shape == (0,) and boxes.shape == (0, 4)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.booleans(),
            st.lists(st.integers(-50, 2000), min_size=2, max_size=2),
            st.lists(st.integers(0, 500), min_size=2, max_size=2),
            st.sampled_from(([], [0, 0, 0, 0], [0])),
        ),
        max_size=40,
    )
)
def test_read_back_property(tmp_path_factory, frames):
    exist = [int(present) for present, *_ in frames]
    rects = [xy + wh if present else absent for present, xy, wh, absent in frames]
    path = _write(tmp_path_factory.mktemp("lab"), {"exist": exist, "gt_rect": rects})
    got_exist, got_boxes = read_labels(path)
    assert got_exist.tolist() == [bool(e) for e in exist]
    for flag, rect, row in zip(exist, rects, got_boxes, strict=True):
        if flag:
            assert row.tolist() == [float(v) for v in rect]
        else:
            assert np.isnan(row).all()


BAD_LABELS = [
    ("not json {", "invalid JSON at line 1"),
    ([1, 2], "top level must be an object"),
    ({"exist": [1]}, "missing key(s) 'gt_rect'"),
    ({"gt_rect": [[1, 2, 3, 4]]}, "missing key(s) 'exist'"),
    ({"exist": 1, "gt_rect": []}, "'exist' must be a list"),
    ({"exist": [1, 0], "gt_rect": [[1, 2, 3, 4]]}, "'exist' has 2 frames but 'gt_rect' has 1"),
    ({"exist": [1, 2], "gt_rect": [[1, 2, 3, 4], [1, 2, 3, 4]]}, "frame 1: 'exist' value 2 is not 0 or 1"),
    ({"exist": [1, 0.5], "gt_rect": [[1, 2, 3, 4], []]}, "frame 1: 'exist' value 0.5"),
    ({"exist": [1.0], "gt_rect": [[1, 2, 3, 4]]}, "frame 0: 'exist' value 1.0"),
    ({"exist": ["1"], "gt_rect": [[1, 2, 3, 4]]}, "frame 0: 'exist' value '1'"),
    ({"exist": [0, None], "gt_rect": [[], []]}, "frame 1: 'exist' value None"),
    ({"exist": [1, 1], "gt_rect": [[1, 2, 3, 4], []]}, "frame 1: present (exist=1) but gt_rect is []"),
    ({"exist": [1], "gt_rect": [[1, 2, 3]]}, "frame 0: present (exist=1) but gt_rect is [1, 2, 3]"),
    ({"exist": [0, 1], "gt_rect": [[], [1, 2, 3, 4, 5]]}, "frame 1: present"),
    ({"exist": [1], "gt_rect": [[1, "2", 3, 4]]}, "frame 0: present"),
    ({"exist": [1], "gt_rect": [None]}, "frame 0: present"),
    ({"exist": [1], "gt_rect": {"0": [1, 2, 3, 4]}}, "'gt_rect' must be a list"),
    (
        {"exist": [1, 1], "gt_rect": [[1, 2, 3, 4], [1, 2, -3, 4]]},
        "frame 1: gt_rect [1, 2, -3, 4] has a negative",
    ),
    ('{"exist": [1], "gt_rect": [[1, 2, 3, NaN]]}', "frame 0: gt_rect [1, 2, 3, nan] has a non-finite value"),
    ('{"exist": [1], "gt_rect": [[1, Infinity, 3, 4]]}', "has a non-finite value"),
]


@pytest.mark.parametrize(("data", "message"), BAD_LABELS)
def test_malformed_labels_name_file_and_problem(tmp_path, data, message):
    path = _write(tmp_path, data, name="visible.json")
    with pytest.raises(DatasetError) as info:
        read_labels(path)
    assert str(path) in str(info.value)
    assert message in str(info.value)


def test_missing_label_file_is_named(tmp_path):
    with pytest.raises(DatasetError, match="label file does not exist") as info:
        read_labels(tmp_path / "infrared.json")
    assert str(tmp_path / "infrared.json") in str(info.value)
