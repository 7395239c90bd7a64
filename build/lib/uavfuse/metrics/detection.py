"""AP@0.5, mAP@[0.5:0.95] (COCO 101-point interpolation) and mIoU, pooled over frames.

Setting: at most one scored box per frame and at most one ground-truth box per frame (single class,
the UAV). Per frame the inputs are the predicted box (all-NaN row: no prediction), its score, and
the ground-truth box (all-NaN row: target absent). With one box each, COCO's greedy matching reduces
to: a prediction is a true positive at threshold τ iff its frame has a GT and IoU ≥ min(τ, 1 − 1e-10)
(pycocotools' rule); otherwise — including any prediction on an absent frame — a false positive.

AP follows pycocotools' ``accumulate``: predictions sorted by descending score, precision made
monotone from the right, read at recall thresholds 0, 0.01, …, 1 with ``searchsorted(side='left')``
(0 beyond the largest recall), averaged over the 101 points. **Ties in score** keep frame order (a
stable sort on −score), which is what pycocotools does when image ids follow frame order. Precision
is tp / (tp + fp) without pycocotools' ``np.spacing(1)`` in the denominator (a < 1e-15 difference).
No present frame → NaN (COCO reports −1); present frames but no prediction → 0.

Own implementation because torchmetrics' MeanAveragePrecision also requires torchvision (not a
dependency of this project) and per-frame Python dicts; here it is one sort and a few cumulative
sums. The tests compare it with pycocotools' COCOeval on random cases with tied scores.
"""

from __future__ import annotations

import numpy as np

from ._checks import as_boxes, as_vector, check_lengths, empty_rows
from .boxes import iou_xywh

COCO_IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
COCO_RECALL_THRESHOLDS = np.linspace(0.0, 1.0, 101)


def _ranked_ious(pred_xywh, score, gt_xywh) -> tuple[np.ndarray, int]:
    """IoU of each prediction with its frame's GT (−1 on absent frames), by descending score; #GT."""
    pred = as_boxes(pred_xywh, "pred_xywh")
    gt = as_boxes(gt_xywh, "gt_xywh")
    s = as_vector(score, "score", allow_nan=True)
    check_lengths(pred_xywh=pred, score=s, gt_xywh=gt)
    has_pred = ~empty_rows(pred, "pred_xywh")
    present = ~empty_rows(gt, "gt_xywh")
    if np.isnan(s[has_pred]).any():
        raise ValueError("score: NaN score on a frame that has a predicted box")
    iou = np.full(len(pred), -1.0)
    both = has_pred & present
    iou[both] = iou_xywh(pred[both], gt[both])
    det_iou, det_score = iou[has_pred], s[has_pred]
    order = np.argsort(-det_score, kind="stable")
    return det_iou[order], int(present.sum())


def _ap_from_ranked(ranked_iou: np.ndarray, n_gt: int, threshold: float) -> float:
    if n_gt == 0:
        return float("nan")
    if ranked_iou.size == 0:
        return 0.0
    tp = np.cumsum(ranked_iou >= min(threshold, 1.0 - 1e-10))
    recall = tp / n_gt
    precision = tp / np.arange(1, ranked_iou.size + 1)
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    idx = np.searchsorted(recall, COCO_RECALL_THRESHOLDS, side="left")
    q = np.where(idx < ranked_iou.size, precision[np.minimum(idx, ranked_iou.size - 1)], 0.0)
    return float(q.mean())


def average_precision_from_iou(iou, score, n_gt: int, iou_thresholds=COCO_IOU_THRESHOLDS) -> np.ndarray:
    """COCO AP at each IoU threshold from the predictions' IoUs with their frame's GT.

    iou: float ``(P,)`` per prediction (≤ 0 for a prediction with nothing to match, e.g. on an absent
    frame); score: float ``(P,)``; n_gt: the number of ground-truth boxes (frames with the target).
    For callers that score boxes against a GT of their own choosing (the fused outputs).
    """
    iou = as_vector(iou, "iou")
    s = as_vector(score, "score")
    check_lengths(iou=iou, score=s)
    ranked = iou[np.argsort(-s, kind="stable")]
    return np.array([_ap_from_ranked(ranked, int(n_gt), float(t)) for t in np.atleast_1d(iou_thresholds)])


def average_precision_per_threshold(
    pred_xywh, score, gt_xywh, iou_thresholds=COCO_IOU_THRESHOLDS
) -> np.ndarray:
    """COCO AP at each IoU threshold: float64 ``(len(iou_thresholds),)``; inputs as in the module doc.

    pred_xywh, gt_xywh: float ``(N, 4)`` ``[x, y, w, h]`` (all-NaN row = none); score: float ``(N,)``,
    higher = more confident, ignored (may be NaN) where there is no prediction.
    """
    ranked, n_gt = _ranked_ious(pred_xywh, score, gt_xywh)
    return np.array([_ap_from_ranked(ranked, n_gt, float(t)) for t in np.atleast_1d(iou_thresholds)])


def average_precision(pred_xywh, score, gt_xywh, *, iou_threshold: float = 0.5) -> float:
    """COCO 101-point AP at one IoU threshold (AP@0.5 by default); see the module doc."""
    return float(average_precision_per_threshold(pred_xywh, score, gt_xywh, [iou_threshold])[0])


def mean_average_precision(pred_xywh, score, gt_xywh, *, iou_thresholds=COCO_IOU_THRESHOLDS) -> float:
    """mAP@[0.5:0.95]: mean of COCO AP over IoU thresholds 0.50, 0.55, …, 0.95 (NaN if no GT)."""
    return float(average_precision_per_threshold(pred_xywh, score, gt_xywh, iou_thresholds).mean())


def mean_iou(pred_xywh, gt_xywh) -> float:
    """mIoU over present frames (GT row not NaN); a frame without prediction scores 0.

    Predictions on absent frames do not enter. No present frame → NaN.
    """
    pred = as_boxes(pred_xywh, "pred_xywh")
    gt = as_boxes(gt_xywh, "gt_xywh")
    check_lengths(pred_xywh=pred, gt_xywh=gt)
    present = ~empty_rows(gt, "gt_xywh")
    has_pred = ~empty_rows(pred, "pred_xywh")
    n_present = int(present.sum())
    if n_present == 0:
        return float("nan")
    both = present & has_pred
    return float(iou_xywh(pred[both], gt[both]).sum() / n_present)
