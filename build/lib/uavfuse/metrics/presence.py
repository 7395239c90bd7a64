"""Presence discrimination from predicted vs true presence booleans (positive class = present).

precision = TP / (TP + FP), recall = TP / (TP + FN), specificity = TN / (TN + FP),
balanced accuracy = (recall + specificity) / 2. A ratio whose denominator is 0 is NaN (and so is the
balanced accuracy if either of its parts is NaN) — never silently 0 or 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import as_bool_vector, check_lengths


@dataclass(frozen=True)
class PresenceScores:
    """Confusion counts and the four presence ratios (floats, NaN where undefined)."""

    tp: int
    fp: int
    tn: int
    fn: int
    precision: float
    recall: float
    specificity: float
    balanced_accuracy: float


def _ratio(num: int, den: int) -> float:
    return num / den if den else float("nan")


def presence_scores(pred_present, true_present) -> PresenceScores:
    """Scores of ``pred_present`` against ``true_present`` (bool ``(N,)`` each, or 0/1)."""
    pred = as_bool_vector(pred_present, "pred_present")
    true = as_bool_vector(true_present, "true_present")
    check_lengths(pred_present=pred, true_present=true)
    tp = int(np.count_nonzero(pred & true))
    fp = int(np.count_nonzero(pred & ~true))
    fn = int(np.count_nonzero(~pred & true))
    tn = len(pred) - tp - fp - fn
    recall = _ratio(tp, tp + fn)
    specificity = _ratio(tn, tn + fp)
    return PresenceScores(
        tp, fp, tn, fn, _ratio(tp, tp + fp), recall, specificity, (recall + specificity) / 2.0
    )
