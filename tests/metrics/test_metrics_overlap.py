"""Histogram overlap coefficient: hand values, limits, symmetry."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from uavfuse.metrics import overlap_coefficient


def test_hand_values():
    # pooled range [0, 2], bins [0, 1) and [1, 2]: a → (.5, .5), b → (0, 1); Σ min = .5
    assert overlap_coefficient([0, 0, 1, 1], [1, 1, 1, 2], bins=2) == 0.5
    # 4 bins on [0, 4]: a → (.5, .5, 0, 0), b → (0, .25, .25, .5); Σ min = .25
    assert overlap_coefficient([0, 1.5], [1.2, 2.5, 3.5, 4], bins=4) == 0.25


def test_limits():
    x = np.random.default_rng(0).normal(size=100)
    assert overlap_coefficient(x, x) == pytest.approx(1.0, abs=1e-15)
    assert overlap_coefficient(x, np.random.default_rng(1).permutation(x)) == pytest.approx(1.0, abs=1e-15)
    assert overlap_coefficient([0, 0.1], [5, 6]) == 0.0  # disjoint
    assert overlap_coefficient([3.0, 3.0], [3.0]) == 1.0  # zero-width pooled range: one shared bin
    assert math.isnan(overlap_coefficient([], [1.0]))
    with pytest.raises(ValueError, match="bins"):
        overlap_coefficient([1.0], [1.0], bins=0)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, 20, elements=st.floats(-3, 3)), arrays(np.float64, 9, elements=st.floats(-3, 3)))
def test_symmetric_and_bounded(a, b):
    ab = overlap_coefficient(a, b, bins=7)
    assert 0.0 <= ab <= 1.0 + 1e-12
    assert ab == pytest.approx(overlap_coefficient(b, a, bins=7), abs=1e-15)


def test_a_range_too_narrow_for_numpy_bins_still_bins():
    """np.histogram cannot make 7 finite bins on [0, 5e-324]; the direct binning can (hypothesis found it)."""
    assert overlap_coefficient(np.zeros(20), np.full(9, 5e-324), bins=7) == 0.0
    assert overlap_coefficient(np.full(3, 5e-324), np.full(2, 5e-324), bins=7) == 1.0
