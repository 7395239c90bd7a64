"""Presence precision/recall/specificity/balanced accuracy: hand values, NaN denominators, sklearn."""

import math

import numpy as np
import pytest

from uavfuse.metrics import presence_scores


def test_hand_values():
    r = presence_scores([1, 1, 0, 0, 1, 0], [1, 0, 0, 1, 1, 1])
    assert (r.tp, r.fp, r.tn, r.fn) == (2, 1, 1, 2)
    assert r.precision == pytest.approx(2 / 3, abs=1e-15)
    assert (r.recall, r.specificity, r.balanced_accuracy) == (0.5, 0.5, 0.5)


def test_zero_denominators_are_nan():
    r = presence_scores([False] * 3, [True] * 3)  # nothing predicted, no absent frame
    assert math.isnan(r.precision) and math.isnan(r.specificity) and math.isnan(r.balanced_accuracy)
    assert r.recall == 0.0
    r = presence_scores([True, False], [False, False])  # no present frame
    assert math.isnan(r.recall) and r.precision == 0.0 and r.specificity == 0.5
    r = presence_scores([], [])
    assert math.isnan(r.precision) and math.isnan(r.recall) and math.isnan(r.specificity)


def test_perfect():
    r = presence_scores([1, 0, 1], [1, 0, 1])
    assert (r.precision, r.recall, r.specificity, r.balanced_accuracy) == (1.0, 1.0, 1.0, 1.0)


def test_against_sklearn():
    from sklearn.metrics import balanced_accuracy_score, precision_score, recall_score

    rng = np.random.default_rng(0)
    true = rng.random(1000) < 0.9
    pred = np.where(rng.random(1000) < 0.8, true, ~true)
    r = presence_scores(pred, true)
    assert r.precision == pytest.approx(precision_score(true, pred), abs=1e-15)
    assert r.recall == pytest.approx(recall_score(true, pred), abs=1e-15)
    assert r.specificity == pytest.approx(recall_score(~true, ~pred), abs=1e-15)
    assert r.balanced_accuracy == pytest.approx(balanced_accuracy_score(true, pred), abs=1e-15)


def test_bad_input():
    with pytest.raises(ValueError, match="0/1"):
        presence_scores([2, 0], [1, 0])
    with pytest.raises(ValueError, match="same length"):
        presence_scores([1], [1, 0])
