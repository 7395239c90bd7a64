"""Intersection over union of axis-aligned boxes given as ``[x, y, w, h]``.

Convention (DESIGN.md §4): ``(x, y)`` is the top-left corner, ``w, h`` the width and height, all in
the same pixel frame, continuous coordinates with **no +1** (a box spans ``[x, x + w) × [y, y + h)``).
Written here (no library computes xywh IoU on numpy with these NaN rules); it is a few array ops.
"""

from __future__ import annotations

import numpy as np

from ._checks import as_boxes


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of broadcastable ``(..., 4)`` validated arrays; NaN anywhere in a pair → NaN; zero union → 0."""
    ax, ay, aw, ah = np.moveaxis(a, -1, 0)
    bx, by, bw, bh = np.moveaxis(b, -1, 0)
    # Clipping the overlap to each width keeps inter <= each area exactly, hence IoU <= 1 in floats
    # (x + w - x need not equal w after rounding).
    iw = np.minimum(np.minimum(ax + aw, bx + bw) - np.maximum(ax, bx), np.minimum(aw, bw))
    ih = np.minimum(np.minimum(ay + ah, by + bh) - np.maximum(ay, by), np.minimum(ah, bh))
    inter = np.maximum(iw, 0.0) * np.maximum(ih, 0.0)
    union = aw * ah + bw * bh - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / union, 0.0)
    return np.where(np.isnan(union), np.nan, iou)


def iou_xywh(a, b) -> np.ndarray:
    """Elementwise IoU: ``a, b`` float ``(N, 4)`` ``[x, y, w, h]`` → float64 ``(N,)`` in ``[0, 1]``.

    A row containing NaN (no box) gives NaN. Two zero-area boxes (union 0) give 0. Negative width
    or height raises ``ValueError``.
    """
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"iou_xywh: a and b must have the same shape, got {a.shape} and {b.shape}")
    return _iou(a, b)


def iou_matrix_xywh(a, b) -> np.ndarray:
    """Pairwise IoU: ``a`` ``(N, 4)``, ``b`` ``(M, 4)`` → float64 ``(N, M)``, same rules as `iou_xywh`."""
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    return _iou(a[:, None, :], b[None, :, :])
