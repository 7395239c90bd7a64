"""Histogram overlap coefficient (OVL) of two samples: 1 = identical distributions, 0 = disjoint.

Both samples are binned on the same ``bins`` equal-width bins spanning the pooled range
[min(a ∪ b), max(a ∪ b)] (np.histogram, last bin closed); each histogram is normalised to sum 1 and
OVL = Σ_bins min(p_a, p_b). Default 50 bins (the study does not state its count; pass ``bins`` to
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
    hi = max(x.max(), y.max())
    hx, _ = np.histogram(x, bins=bins, range=(lo, hi))
    hy, _ = np.histogram(y, bins=bins, range=(lo, hi))
    return float(np.minimum(hx / x.size, hy / y.size).sum())
