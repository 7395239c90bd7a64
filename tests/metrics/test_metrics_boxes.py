"""IoU on [x, y, w, h]: hand values, NaN rules, invariants."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from uavfuse.metrics import iou_matrix_xywh, iou_xywh


def test_hand_values():
    a = [[0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 2, 2]]
    b = [[0, 0, 10, 10], [5, 0, 10, 10], [10, 0, 10, 10], [2, 2, 4, 4], [1, 1, 2, 2]]
    # identical 1; half shift 50/150; touching edges 0 (no +1 convention); contained 16/100; 1/7
    np.testing.assert_allclose(iou_xywh(a, b), [1.0, 1 / 3, 0.0, 0.16, 1 / 7], rtol=1e-15)


def test_no_plus_one_convention():
    # with a +1 convention these 1-pixel boxes would overlap; here they only touch
    assert iou_xywh([[0, 0, 1, 1]], [[1, 0, 1, 1]])[0] == 0.0


def test_nan_rows_and_degenerate():
    out = iou_xywh([[np.nan] * 4, [0, 0, 0, 0], [3, 3, 0, 0]], [[0, 0, 1, 1], [0, 0, 0, 0], [0, 0, 10, 10]])
    assert np.isnan(out[0]) and out[1] == 0.0 and out[2] == 0.0


def test_bad_input():
    with pytest.raises(ValueError, match="negative width"):
        iou_xywh([[0, 0, -1, 1]], [[0, 0, 1, 1]])
    with pytest.raises(ValueError, match="shape"):
        iou_xywh([[0, 0, 1, 1]], [[0, 0, 1, 1], [0, 0, 1, 1]])
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        iou_xywh([[0, 0, 1]], [[0, 0, 1]])


def test_identical_boxes_with_rounding_give_exactly_one_or_less():
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(0, 1000, (1000, 2)), rng.uniform(0.1, 50, (1000, 2))])
    out = iou_xywh(a, a)
    assert out.max() <= 1.0 and out.min() > 1 - 1e-12


boxes = arrays(np.float64, (5, 4), elements=st.floats(0, 100, allow_nan=False))


@settings(max_examples=50, deadline=None)
@given(boxes, boxes)
def test_properties(a, b):
    ab = iou_xywh(a, b)
    assert np.all((ab >= 0) & (ab <= 1))
    np.testing.assert_array_equal(ab, iou_xywh(b, a))
    m = iou_matrix_xywh(a, b[:3])
    assert m.shape == (5, 3)
    np.testing.assert_array_equal(np.diag(m), ab[:3])
    np.testing.assert_array_equal(m.T, iou_matrix_xywh(b[:3], a))
