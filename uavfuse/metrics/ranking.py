"""Rank-based uncertainty metrics: AUROC, AURC, sparsification curves + AUSE, Spearman ρ.

AURC (area under the risk–coverage curve, Geifman et al. 2019) orders the frames by uncertainty, most
certain first; the risk at coverage k/N is the failure rate of the k most certain, and AURC is its mean
over k = 1 … N. Ties in uncertainty enter together: within a tied group the failures are spread evenly,
which is the expected risk over every order of the tie, so the value does not depend on frame order.

AUROC is the Mann–Whitney statistic on average ranks (scipy.stats.rankdata), exact with ties
(a tied positive/negative pair counts 1/2), O(N log N); equal to sklearn's ``roc_auc_score``.
Spearman ρ is scipy.stats.spearmanr; constant input returns NaN without scipy's warning. scipy.stats is
imported on first use: it costs about a second, which the commands that never rank (``detect``) skip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import as_bool_vector, as_vector, check_lengths


def auroc(scores, labels) -> float:
    """Area under the ROC curve of ``scores`` (float ``(N,)``, higher = more likely positive) for
    ``labels`` (bool ``(N,)``, True = positive, e.g. a failure). Only one class present → NaN."""
    s = as_vector(scores, "scores")
    y = as_bool_vector(labels, "labels")
    check_lengths(scores=s, labels=y)
    n_pos = int(y.sum())
    n_neg = len(y) - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    from scipy import stats

    rank_sum = stats.rankdata(s)[y].sum()
    return float((rank_sum - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def aurc(uncertainty, failure) -> float:
    """Area under the risk–coverage curve of ``failure`` (bool ``(N,)``) by ``uncertainty`` (float
    ``(N,)``, lower = more certain; module docs), in [0, 1], lower is better; NaN when N = 0."""
    u = as_vector(uncertainty, "uncertainty")
    f = as_bool_vector(failure, "failure")
    n = check_lengths(uncertainty=u, failure=f)
    if n == 0:
        return float("nan")
    order = np.argsort(u, kind="stable")
    _, start, counts = np.unique(u[order], return_index=True, return_counts=True)
    cum = np.concatenate([[0.0], np.cumsum(f[order], dtype=np.float64)])
    group = np.repeat(np.arange(start.size), counts)
    before, size = start[group], counts[group]
    in_group = (cum[start + counts] - cum[start])[group]
    k = np.arange(1, n + 1)
    risk = (cum[before] + (k - before) * in_group / size) / k
    return float(risk.mean())


def spearman_rho(x, y) -> float:
    """Spearman rank correlation (scipy.stats.spearmanr, average ranks for ties) of two float
    ``(N,)`` arrays; NaN when N < 2 or either input is constant."""
    a = as_vector(x, "x")
    b = as_vector(y, "y")
    n = check_lengths(x=a, y=b)
    if n < 2 or a.min() == a.max() or b.min() == b.max():
        return float("nan")
    from scipy import stats

    return float(stats.spearmanr(a, b).statistic)


@dataclass(frozen=True)
class SparsificationResult:
    """Sparsification curves on ``fractions`` (``(n_steps + 1,)``, 0 … 1) and their AUSE."""

    fractions: np.ndarray
    curve: np.ndarray
    oracle: np.ndarray
    ause: float


def sparsification(error, uncertainty, *, n_steps: int = 100) -> SparsificationResult:
    """Sparsification of ``error`` (float ``(N,)``, e.g. 1 − IoU) by ``uncertainty`` (float ``(N,)``,
    e.g. σ̂²) against the oracle that removes the largest errors first.

    At fraction f_i = i / n_steps, the k_i = ⌊i·N / n_steps⌋ most uncertain samples are removed and
    the curve is the **raw mean error** of the rest (not normalised by the full-set error); at least
    one sample is always kept, so the last point is the error of the least uncertain sample (oracle:
    the smallest error). Samples tied in uncertainty are removed as a block in expectation: the curve
    is the expected value over a random order within ties (the removed sum is interpolated linearly
    inside a tie block), so it does not depend on input order. AUSE = trapezoid of (curve − oracle)
    over f ∈ [0, 1]; it is ≥ 0. N = 0 → NaN curves and AUSE.
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    e = as_vector(error, "error")
    u = as_vector(uncertainty, "uncertainty")
    n = check_lengths(error=e, uncertainty=u)
    fractions = np.arange(n_steps + 1) / n_steps
    if n == 0:
        nan = np.full(n_steps + 1, np.nan)
        return SparsificationResult(fractions, nan, nan.copy(), float("nan"))
    k = np.minimum(np.arange(n_steps + 1) * n // n_steps, n - 1)
    kept = n - k

    order = np.argsort(-u, kind="stable")
    u_sorted = u[order]
    cum = np.concatenate(([0.0], np.cumsum(e[order])))
    starts = np.flatnonzero(np.concatenate(([True], u_sorted[1:] != u_sorted[:-1])))
    ends = np.append(starts[1:], n)
    g = np.searchsorted(starts, k, side="right") - 1
    s, t = starts[g], ends[g]
    removed = cum[s] + (k - s) * (cum[t] - cum[s]) / (t - s)
    curve = (cum[n] - removed) / kept

    cum_oracle = np.concatenate(([0.0], np.cumsum(np.sort(e)[::-1])))
    oracle = (cum_oracle[n] - cum_oracle[k]) / kept
    ause = float(np.trapezoid(curve - oracle, fractions))
    return SparsificationResult(fractions, curve, oracle, ause)
