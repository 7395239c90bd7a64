"""The IoU-level entry points agree with the box-level metrics and score foreign GT as documented."""

import numpy as np

from uavfuse.metrics import (
    antiuav_acc_arrays,
    antiuav_acc_from_iou,
    average_precision_from_iou,
    average_precision_per_threshold,
    iou_xywh,
)


def _random_frames(rng, n=400):
    gt = np.column_stack([rng.uniform(0, 50, (n, 2)), rng.uniform(5, 20, (n, 2))])
    pred = gt + rng.normal(0, 4, (n, 4))
    pred[:, 2:] = np.abs(pred[:, 2:]) + 1
    exist = rng.random(n) < 0.8
    empty = rng.random(n) < 0.2
    pred[empty] = np.nan
    gt[~exist] = np.nan
    return pred, gt, exist, empty, rng.integers(0, 7, n), rng.random(n)


def test_acc_from_iou_equals_box_form_for_every_variant():
    pred, gt, exist, empty, seq, _ = _random_frames(np.random.default_rng(0))
    iou = np.zeros(len(pred))
    both = exist & ~empty
    iou[both] = iou_xywh(pred[both], gt[both])
    for variant in ("antiuav", "edtc", "sa"):
        np.testing.assert_allclose(
            antiuav_acc_from_iou(iou, empty, exist, seq, variant=variant),
            antiuav_acc_arrays(pred, gt, exist, seq, variant=variant),
        )


def test_acc_from_iou_hand_value_with_foreign_gt():
    # 4 frames present, one box scored against an absent modality (IoU 0), one empty:
    # (0.8 + 0 + 0.6 + 0) / 4 - 0.2 * (1 / 4) ** 0.3
    acc = antiuav_acc_from_iou(
        [0.8, 0.0, 0.6, 0.0], [False, False, False, True], [True] * 4, [0, 0, 0, 0], variant="antiuav"
    )
    np.testing.assert_allclose(acc, [1.4 / 4 - 0.2 * 0.25**0.3])


def test_ap_from_iou_equals_box_form():
    pred, gt, exist, empty, _, score = _random_frames(np.random.default_rng(1))
    has = ~empty
    iou = np.full(len(pred), -1.0)
    both = has & exist
    iou[both] = iou_xywh(pred[both], gt[both])
    np.testing.assert_allclose(
        average_precision_from_iou(iou[has], score[has], int(exist.sum())),
        average_precision_per_threshold(pred, score, gt),
    )


def test_ap_from_iou_hand_value():
    # ranked by score: TP, FP, TP with 4 GT -> precision envelope 1 to recall .25, 2/3 to recall .5.
    ap = average_precision_from_iou([0.9, 0.1, 0.7], [0.9, 0.8, 0.7], 4, [0.5])
    expected = (26 * 1.0 + 25 * (2 / 3)) / 101
    np.testing.assert_allclose(ap, [expected])
