"""Expected calibration error (equal-width bins, top-label) with reliability-diagram data.

ECE = Σ_b (n_b / N) · |acc_b − conf_b| over non-empty bins (Guo et al. 2017). Bins are the
``n_bins`` equal-width intervals of [0, 1] with edges ``np.linspace(0, 1, n_bins + 1)``, right-closed
``(e_b, e_{b+1}]`` as in Guo et al.'s code, with a confidence of exactly 0 put in the first bin.
torchmetrics' ``MulticlassCalibrationError`` computes the same top-label ECE but with left-closed
bins and a separate extra bin for confidence exactly 1.0, so the two differ only for confidences on
an edge; here 1.0 falls in the last bin. Written with np.bincount for speed and for the per-bin data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import as_bool_vector, as_vector, check_lengths


@dataclass(frozen=True)
class CalibrationResult:
    """ECE and per-bin reliability data (``(n_bins,)`` arrays; NaN confidence/accuracy in empty bins)."""

    ece: float
    bin_edges: np.ndarray
    bin_confidence: np.ndarray
    bin_accuracy: np.ndarray
    bin_count: np.ndarray


def calibration_from_confidence(confidence, correct, *, n_bins: int = 10) -> CalibrationResult:
    """ECE from per-sample confidence in [0, 1] (float ``(N,)``) and correctness (bool ``(N,)``).

    N = 0 → ECE NaN, all bins empty.
    """
    if n_bins < 1:
        raise ValueError(f"n_bins must be >= 1, got {n_bins}")
    conf = as_vector(confidence, "confidence")
    ok = as_bool_vector(correct, "correct")
    n = check_lengths(confidence=conf, correct=ok)
    if n and (conf.min() < 0 or conf.max() > 1):
        raise ValueError("confidence: values must lie in [0, 1]")
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.searchsorted(edges, conf, side="left") - 1, 0, n_bins - 1)
    count = np.bincount(idx, minlength=n_bins)
    conf_sum = np.bincount(idx, weights=conf, minlength=n_bins)
    acc_sum = np.bincount(idx, weights=ok.astype(np.float64), minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        bin_conf = conf_sum / count
        bin_acc = acc_sum / count
    ece = float(np.abs(acc_sum - conf_sum).sum() / n) if n else float("nan")
    return CalibrationResult(ece, edges, bin_conf, bin_acc, count)


def top_label_calibration(probs, labels, *, n_bins: int = 10) -> CalibrationResult:
    """Top-label ECE: probs float ``(N, K)`` in [0, 1] (rows are class probabilities, class order
    ``[uav, background]`` in this project), labels int ``(N,)`` in ``[0, K)``.

    confidence = max_k probs, correct = (argmax_k probs == label); an argmax tie picks the lower
    class index (numpy's argmax).
    """
    p = np.asarray(probs, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] < 2:
        raise ValueError(f"probs: expected shape (N, K) with K >= 2, got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("probs: non-finite value")
    y = np.asarray(labels)
    if y.ndim != 1 or (y.size and not np.issubdtype(y.dtype, np.integer)):
        raise ValueError(f"labels: expected a 1-D integer array, got dtype {y.dtype}, shape {y.shape}")
    check_lengths(probs=p, labels=y)
    if y.size and (y.min() < 0 or y.max() >= p.shape[1]):
        raise ValueError(f"labels: values must lie in [0, {p.shape[1]})")
    return calibration_from_confidence(p.max(axis=1), p.argmax(axis=1) == y, n_bins=n_bins)
