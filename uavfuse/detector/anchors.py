"""YOLOv5 anchors: defaults, the reference's fitness / best-possible-recall metric, and a k-means refit.

All anchors and box sizes here are (width, height) in **pixels at the training input scale**; the model
stores them divided by the level stride (grid units).

Metric (as YOLOv5's autoanchor defines it): for a box (w, h) and an anchor (a_w, a_h) the match ratio is
``m = min(w/a_w, a_w/w, h/a_h, a_h/h)`` ∈ (0, 1] — the worse side of the two; YOLOv5's target assignment
uses the same criterion (a box is assigned to an anchor iff ``m > 1/thr``, ``anchor_t = thr = 4``). Per box,
``best = max over anchors of m``.
- BPR (best possible recall) = share of boxes with ``best > 1/thr``;
- AAT (anchors above threshold) = mean number of anchors per box with ``m > 1/thr``;
- fitness = mean over boxes of ``best · [best > 1/thr]`` (the quantity autoanchor maximises).

Note: at thr = 4 the default P3 anchors (10, 13), (16, 30), (33, 23) already reach BPR = 1 for square
6–24 px targets (10×13 matches 3.25–40 px squares); for tiny targets the default anchors are bad not in
BPR but in match quality (fitness) and in how few anchors match (AAT), which the refit improves.

Refit (:func:`fit_anchors`): k-means on whitened (w, h) with ``scipy.cluster.vq.kmeans`` (best of 30
runs, as the reference), centroids sorted by area and dealt to levels smallest-first.
Optionally (``evolve > 0``) the centroids are then refined by the reference's mutation search on the
fitness above (keep a random multiplicative perturbation iff it raises fitness). K-means is the default
because it recovers the size clusters directly; the evolution only trades cluster fidelity for the
ratio metric and is off unless asked for.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from uavfuse.errors import ConfigError

#: Reference YOLOv5 v7.0 anchors in pixels, per pyramid level (P3/8, P4/16, P5/32), (w, h) pairs.
DEFAULT_ANCHORS_PX: dict[int, tuple[tuple[int, int], ...]] = {
    3: ((10, 13), (16, 30), (33, 23)),
    4: ((30, 61), (62, 45), (59, 119)),
    5: ((116, 90), (156, 198), (373, 326)),
}


def default_anchors(levels: tuple[int, ...] = (3, 4, 5)) -> np.ndarray:
    """Reference anchors for the given pyramid levels: float64 array [len(levels), 3, 2] in pixels."""
    unknown = [lv for lv in levels if lv not in DEFAULT_ANCHORS_PX]
    if unknown:
        raise ConfigError(f"no default anchors for pyramid levels {unknown}; known levels are 3, 4, 5")
    return np.array([DEFAULT_ANCHORS_PX[lv] for lv in levels], dtype=np.float64)


def check_anchor_order(anchors: Tensor, strides: Tensor) -> Tensor:
    """Return ``anchors`` [L, A, 2] with levels flipped iff their mean anchor area runs against the stride
    order (the reference's ``check_anchor_order``); warns when it flips. Pure: the input is not modified."""
    area = anchors.prod(-1).mean(-1)
    da = area[-1] - area[0]
    ds = strides[-1] - strides[0]
    if da != 0 and torch.sign(da) != torch.sign(ds):
        warnings.warn("anchor levels were in reverse order of stride; flipped them", stacklevel=2)
        return anchors.flip(0)
    return anchors


class AnchorFitness(NamedTuple):
    """Anchor quality for a set of boxes (see the module docstring for the definitions)."""

    bpr: float
    aat: float
    fitness: float
    mean_best_ratio: float


def _validate_wh(wh: np.ndarray) -> np.ndarray:
    wh = np.asarray(wh, dtype=np.float64)
    if wh.ndim != 2 or wh.shape[1] != 2 or wh.shape[0] == 0:
        raise ConfigError(f"box sizes wh must be a non-empty array [N, 2] of (w, h) pixels, got {wh.shape}")
    if not np.all(np.isfinite(wh)) or np.any(wh <= 0):
        raise ConfigError("box sizes wh must be finite and > 0 pixels")
    return wh


def _ratios(anchors: np.ndarray, wh: np.ndarray) -> np.ndarray:
    """Match ratio m [N, K] of every box against every anchor."""
    r = wh[:, None, :] / anchors[None, :, :]
    return np.minimum(r, 1.0 / r).min(axis=2)


def _fitness(anchors: np.ndarray, wh: np.ndarray, thr: float) -> float:
    best = _ratios(anchors, wh).max(axis=1)
    return float(np.mean(best * (best > 1.0 / thr)))


def anchor_fitness(anchors: np.ndarray | Tensor, wh: np.ndarray, thr: float = 4.0) -> AnchorFitness:
    """BPR, AAT, fitness and mean best ratio of ``anchors`` [..., 2] (pixels) for boxes ``wh`` [N, 2]
    (pixels, same scale); all anchors of all levels are pooled, as in the reference."""
    if thr <= 1.0:
        raise ConfigError(f"anchor ratio threshold must be > 1, got {thr}")
    wh = _validate_wh(wh)
    k = np.asarray(anchors.detach().cpu() if isinstance(anchors, Tensor) else anchors, dtype=np.float64)
    k = k.reshape(-1, 2)
    if k.shape[0] == 0 or np.any(k <= 0) or not np.all(np.isfinite(k)):
        raise ConfigError("anchors must be a non-empty array [..., 2] of finite (w, h) > 0 pixels")
    m = _ratios(k, wh)
    best = m.max(axis=1)
    above = best > 1.0 / thr
    return AnchorFitness(
        bpr=float(above.mean()),
        aat=float((m > 1.0 / thr).sum(axis=1).mean()),
        fitness=float(np.mean(best * above)),
        mean_best_ratio=float(best.mean()),
    )


def _evolve(
    k: np.ndarray, wh: np.ndarray, generations: int, thr: float, rng: np.random.Generator
) -> np.ndarray:
    """Mutation search maximising fitness: per generation each anchor side is scaled, with probability
    0.9, by ``1 + σ·N(0, 1)`` (σ = 0.1 × a uniform draw), clipped to [0.3, 3] and the result to ≥ 2 px;
    the candidate replaces ``k`` iff it has strictly higher fitness."""
    best_f = _fitness(k, wh, thr)
    for _ in range(generations):
        v = np.ones_like(k)
        while np.all(v == 1.0):
            v = ((rng.random(k.shape) < 0.9) * rng.random() * rng.standard_normal(k.shape) * 0.1 + 1.0).clip(
                0.3, 3.0
            )
        cand = (k * v).clip(min=2.0)
        f = _fitness(cand, wh, thr)
        if f > best_f:
            best_f, k = f, cand
    return k


def fit_anchors(
    wh: np.ndarray,
    num_levels: int,
    per_level: int = 3,
    *,
    seed: int = 0,
    evolve: int = 0,
    thr: float = 4.0,
    min_size: float = 2.0,
) -> np.ndarray:
    """Anchors for boxes ``wh`` [N, 2] (pixels at the training input scale) by k-means.

    Boxes with both sides < ``min_size`` px are dropped (as the reference: they are label noise and would
    pull a centroid). Returns float64 [num_levels, per_level, 2] pixels sorted by area ascending, so the
    smallest anchors go to the finest level. ``evolve`` generations of the reference's fitness search
    (module docstring) follow if > 0. Deterministic for a given ``seed``.
    """
    wh = _validate_wh(wh)
    if num_levels < 1 or per_level < 1:
        raise ConfigError(f"need num_levels >= 1 and per_level >= 1, got {num_levels}, {per_level}")
    if evolve < 0 or thr <= 1.0:
        raise ConfigError(f"need evolve >= 0 and thr > 1, got evolve={evolve}, thr={thr}")
    n = num_levels * per_level
    wh = wh[(wh >= min_size).any(axis=1)]
    if len(wh) < n:
        raise ConfigError(f"need at least {n} boxes of >= {min_size} px to fit {n} anchors, got {len(wh)}")
    rng = np.random.default_rng(seed)
    scale = wh.std(axis=0)
    scale[scale == 0] = 1.0
    from scipy.cluster.vq import kmeans  # training only: scipy costs inference a second to import

    centroids, _ = kmeans(wh / scale, n, iter=30, rng=rng)
    if len(centroids) != n:
        raise ConfigError(
            f"k-means found only {len(centroids)} distinct box-size clusters for {n} anchors; "
            "use fewer anchors"
        )
    k = centroids * scale
    if evolve:
        k = _evolve(k, wh, evolve, thr, rng)
    k = k[np.argsort(k.prod(axis=1))]
    return k.reshape(num_levels, per_level, 2)
