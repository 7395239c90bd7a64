"""Histogram overlap coefficient (OVL) of two samples: 1 = identical distributions, 0 = disjoint.

Both samples are binned on the same ``bins`` equal-width bins spanning the pooled range
[min(a ∪ b), max(a ∪ b)] (as np.histogram: half-open bins, the last one closed); each histogram is
normalised to sum 1 and OVL = Σ_bins min(p_a, p_b). The bin of v is ⌊(v − min) / (max − min) · bins⌋,
computed directly (np.histogram refuses a range too narrow for finite-sized bins, e.g. [0, 5e-324]);
a zero-width range is one bin. Default 50 bins (the study does not state its count; pass ``bins`` to
match a figure). The study applies it to log σ̂²: pass the transformed values.
"""

from __future__ import annotations

import numpy as np

from ._checks import as_vector


def overlap_coefficient(a, b, *, bins: int = 50) -> float:
    """OVL of float ``(N,)`` and ``(M,)`` samples; NaN if either is empty; 1 if all values are equal."""
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    x = as_vector(a, "a")
    y = as_vector(b, "b")
    if x.size == 0 or y.size == 0:
        return float("nan")
    lo = min(x.min(), y.min())
    width = max(x.max(), y.max()) - lo
    hx, hy = (_histogram(v, lo, width, bins) for v in (x, y))
    return float(np.minimum(hx / x.size, hy / y.size).sum())


def _histogram(values: np.ndarray, lo: float, width: float, bins: int) -> np.ndarray:
    if width == 0:
        return np.bincount(np.zeros(values.size, dtype=np.int64), minlength=bins)
    index = np.floor((values - lo) / width * bins).astype(np.int64)
    return np.bincount(np.clip(index, 0, bins - 1), minlength=bins)
