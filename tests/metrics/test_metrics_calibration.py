"""Top-label ECE and reliability data: hand values, bin edges, limits, torchmetrics."""

import math

import numpy as np
import pytest
import torch
from torchmetrics.classification import MulticlassCalibrationError

from uavfuse.metrics import calibration_from_confidence, top_label_calibration


def test_hand_values_from_confidence():
    res = calibration_from_confidence([0.15, 0.25, 0.25, 0.95, 0.95, 0.95, 0.95], [0, 1, 0, 1, 1, 1, 0])
    # bins (0.1,0.2]: conf .15 acc 0 n 1 | (0.2,0.3]: .25, .5, 2 | (0.9,1]: .95, .75, 4
    assert res.ece == pytest.approx((1 * 0.15 + 2 * 0.25 + 4 * 0.2) / 7, abs=1e-15)  # 1.45/7
    assert res.ece == pytest.approx(0.20714285714285713, abs=1e-15)
    np.testing.assert_array_equal(res.bin_count, [0, 1, 2, 0, 0, 0, 0, 0, 0, 4])
    np.testing.assert_allclose(res.bin_confidence[[1, 2, 9]], [0.15, 0.25, 0.95])
    np.testing.assert_allclose(res.bin_accuracy[[1, 2, 9]], [0.0, 0.5, 0.75])
    assert np.isnan(res.bin_confidence[0]) and np.isnan(res.bin_accuracy[5])
    np.testing.assert_allclose(res.bin_edges, np.linspace(0, 1, 11))


def test_hand_values_top_label():
    res = top_label_calibration([[0.8, 0.2], [0.3, 0.7], [0.6, 0.4]], [0, 0, 1])
    # confidences .8 .7 .6, correct 1 0 0 → (0.2 + 0.7 + 0.6) / 3
    assert res.ece == pytest.approx(0.5, abs=1e-15)
    np.testing.assert_array_equal(np.flatnonzero(res.bin_count), [5, 6, 7])


def test_bins_are_right_closed():
    res = calibration_from_confidence([0.0, 0.2, 0.3, 0.7, 1.0], [1, 1, 1, 1, 1])
    np.testing.assert_array_equal(res.bin_count, [1, 1, 1, 0, 0, 0, 1, 0, 0, 1])


def test_limits_and_edge_cases():
    assert calibration_from_confidence([1.0, 1.0], [True, True]).ece == 0.0  # confident and right
    assert calibration_from_confidence([1.0, 1.0], [False, False]).ece == 1.0  # confident and wrong
    res = calibration_from_confidence([], [])
    assert math.isnan(res.ece) and res.bin_count.sum() == 0
    # argmax tie picks the lower class index (uav)
    assert top_label_calibration([[0.5, 0.5]], [0]).ece == 0.5
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        calibration_from_confidence([1.2], [1])
    with pytest.raises(ValueError, match="labels"):
        top_label_calibration([[0.5, 0.5]], [2])
    with pytest.raises(ValueError, match="n_bins"):
        calibration_from_confidence([0.5], [1], n_bins=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_against_torchmetrics(seed):
    rng = np.random.default_rng(seed)
    n, k = 500, int(rng.integers(2, 5))
    logits = rng.normal(0, 2, (n, k))
    probs = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    labels = rng.integers(0, k, n)
    ref = MulticlassCalibrationError(num_classes=k, n_bins=10, norm="l1")
    ref.update(torch.tensor(probs, dtype=torch.float64), torch.tensor(labels))
    # torchmetrics casts confidences to float32, hence the tolerance
    assert top_label_calibration(probs, labels).ece == pytest.approx(float(ref.compute()), abs=1e-6)
    conf32 = probs.max(axis=1).astype(np.float32).astype(np.float64)
    ours32 = calibration_from_confidence(conf32, probs.argmax(axis=1) == labels).ece
    assert ours32 == pytest.approx(float(ref.compute()), abs=1e-7)
