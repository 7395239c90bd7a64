"""AP@0.5 / mAP (COCO 101-point) and mIoU: hand values, ties, edge cases, brute force, pycocotools."""

import math

import numpy as np
import pytest

from uavfuse.metrics import (
    COCO_IOU_THRESHOLDS,
    average_precision,
    average_precision_per_threshold,
    mean_average_precision,
    mean_iou,
)

NAN4 = [np.nan] * 4
# f0: IoU 1 (score .9) | f1: box on an absent frame (.8) | f2: IoU 0.62 (.7) | f3: present, no box
PRED = np.array([[0, 0, 10, 10], [5, 5, 3, 3], [0, 0, 6.2, 10], NAN4])
SCORE = np.array([0.9, 0.8, 0.7, np.nan])
GT = np.array([[0, 0, 10, 10], NAN4, [0, 0, 10, 10], [3, 3, 4, 4]])


def test_hand_values():
    # τ ≤ 0.6: ranked TP, FP, TP with 3 GT → recall (1/3, 1/3, 2/3), envelope precision (1, 2/3, 2/3):
    # recall points 0..0.33 read 1 (34 points), 0.34..0.66 read 2/3 (33), 0.67..1 read 0 → 56/101.
    # τ ≥ 0.65: TP, FP, FP → only points 0..0.33 read 1 → 34/101.
    assert average_precision(PRED, SCORE, GT) == pytest.approx(56 / 101, abs=1e-15)
    per = average_precision_per_threshold(PRED, SCORE, GT)
    np.testing.assert_allclose(per, [56 / 101] * 3 + [34 / 101] * 7, rtol=0, atol=1e-15)
    assert mean_average_precision(PRED, SCORE, GT) == pytest.approx(406 / 1010, abs=1e-15)
    # mIoU over the 3 present frames; the miss scores 0, the absent-frame box is ignored
    assert mean_iou(PRED, GT) == pytest.approx((1 + 0.62 + 0) / 3, abs=1e-15)


def test_ties_keep_frame_order():
    gt = np.array([NAN4, [0, 0, 1, 1]])
    pred = np.array([[5, 5, 1, 1], [0, 0, 1, 1]])  # FP on frame 0, TP on frame 1, same score
    assert average_precision(pred, [0.5, 0.5], gt) == 0.5  # FP ranked first: precision 1/2 at recall 1
    assert average_precision(pred[::-1], [0.5, 0.5], gt[::-1]) == 1.0  # TP ranked first


def test_edge_cases():
    absent = np.array([NAN4, NAN4])
    assert math.isnan(average_precision([[0, 0, 1, 1], NAN4], [0.3, np.nan], absent))  # no positives
    assert math.isnan(mean_average_precision(absent, [np.nan] * 2, absent))
    assert math.isnan(mean_iou([[0, 0, 1, 1], NAN4], absent))
    present = np.array([[0, 0, 1, 1], [0, 0, 1, 1]])
    assert average_precision(absent, [np.nan] * 2, present) == 0.0  # no predictions
    assert mean_iou(absent, present) == 0.0
    assert mean_average_precision(present, [0.1, 0.2], present) == 1.0  # perfect
    assert mean_iou(present, present) == 1.0
    assert average_precision([[0, 0, 1, 1]], [0.2], [[0, 0, 1, 2]]) == 1.0  # IoU exactly 0.5 matches
    assert average_precision([[0, 0, 1, 1]], [0.2], [[0, 0, 1, 2]], iou_threshold=0.51) == 0.0
    with pytest.raises(ValueError, match="NaN score"):
        average_precision(present, [0.1, np.nan], present)


def _iou(p, g):
    ix = max(0.0, min(p[0] + p[2], g[0] + g[2]) - max(p[0], g[0]))
    iy = max(0.0, min(p[1] + p[3], g[1] + g[3]) - max(p[1], g[1]))
    u = p[2] * p[3] + g[2] * g[3] - ix * iy
    return ix * iy / u if u > 0 else 0.0


def _coco_ap_bruteforce(pred, score, gt, thr):
    """COCO-style AP written from the definition: per-image greedy matching, global ranking by score
    (ties in image order), interpolated precision max{p(j) : recall(j) ≥ r} at r = 0, 0.01, …, 1."""
    dets = []  # (score, image, is_tp)
    n_gt = 0
    for i in range(len(pred)):
        gt_boxes = [] if np.isnan(gt[i]).all() else [gt[i]]
        n_gt += len(gt_boxes)
        matched = [False] * len(gt_boxes)
        if np.isnan(pred[i]).all():
            continue
        best, best_j = min(thr, 1 - 1e-10), -1
        for j, g in enumerate(gt_boxes):
            if not matched[j] and _iou(pred[i], g) >= best:
                best, best_j = _iou(pred[i], g), j
        if best_j >= 0:
            matched[best_j] = True
        dets.append((score[i], i, best_j >= 0))
    if n_gt == 0:
        return float("nan")
    dets.sort(key=lambda d: (-d[0], d[1]))
    tp = fp = 0
    curve = []
    for _, _, hit in dets:
        tp += hit
        fp += not hit
        curve.append((tp / n_gt, tp / (tp + fp)))
    total = 0.0
    for r in np.linspace(0, 1, 101):
        total += max((p for rc, p in curve if rc >= r), default=0.0)
    return total / 101


def _random_case(rng, n):
    """Integer boxes (exact IoUs), ~20 % absent frames, ~20 % missing predictions, tied scores."""
    present = rng.random(n) < 0.8
    anywhere = np.column_stack([rng.integers(0, 50, (n, 2)), rng.integers(8, 30, (n, 2))]).astype(float)
    gt = np.where(present[:, None], anywhere, np.nan)
    jitter = rng.integers(-3, 4, (n, 4)) * rng.integers(0, 2, (n, 1))  # half the boxes exact
    pred = np.where(present[:, None], gt, anywhere[::-1]) + jitter
    pred[rng.random(n) < 0.2] = np.nan
    score = rng.integers(0, 6, n) / 5.0  # coarse scores: many ties
    return pred, score, gt


def test_against_bruteforce_coco():
    rng = np.random.default_rng(3)
    for _ in range(15):
        pred, score, gt = _random_case(rng, int(rng.integers(1, 40)))
        ours = average_precision_per_threshold(pred, score, gt)
        ref = [_coco_ap_bruteforce(pred, score, gt, t) for t in COCO_IOU_THRESHOLDS]
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)


def test_against_pycocotools_cocoeval():
    """The reference implementation itself (torchmetrics' MeanAveragePrecision wraps it but also needs
    torchvision, which this project does not install); skipped while pycocotools is not installed."""
    pytest.importorskip("pycocotools")
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    rng = np.random.default_rng(4)
    for _ in range(5):
        pred, score, gt = _random_case(rng, 30)
        has_p = ~np.isnan(pred).all(axis=1)
        has_g = ~np.isnan(gt).all(axis=1)
        coco_gt = COCO()
        coco_gt.dataset = {
            "images": [{"id": i + 1} for i in range(len(gt))],
            "categories": [{"id": 1, "name": "uav"}],
            "annotations": [
                {
                    "id": i + 1,
                    "image_id": i + 1,
                    "category_id": 1,
                    "bbox": gt[i].tolist(),
                    "area": float(gt[i, 2] * gt[i, 3]),
                    "iscrowd": 0,
                }
                for i in np.flatnonzero(has_g)
            ],
        }
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(
            [
                {"image_id": int(i) + 1, "category_id": 1, "bbox": pred[i].tolist(), "score": float(score[i])}
                for i in np.flatnonzero(has_p)
            ]
        )
        ev = COCOeval(coco_gt, coco_dt, "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
        assert mean_average_precision(pred, score, gt) == pytest.approx(ev.stats[0], abs=1e-12)
        assert average_precision(pred, score, gt) == pytest.approx(ev.stats[1], abs=1e-12)
