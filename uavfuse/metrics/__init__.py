"""The study's metrics as pure functions of numpy arrays (DESIGN.md §4); no I/O, no other uavfuse imports.

Boxes are ``[x, y, w, h]`` (top-left corner, width, height, no +1); an all-NaN row means "no box".
Bad input raises ``ValueError`` naming the argument.
"""

from .antiuav import (
    ACC_VARIANTS,
    AccCounts,
    antiuav_acc,
    antiuav_acc_arrays,
    antiuav_acc_counts,
    antiuav_acc_dataset,
    antiuav_acc_from_iou,
)
from .boxes import iou_matrix_xywh, iou_xywh
from .calibration import CalibrationResult, calibration_from_confidence, top_label_calibration
from .detection import (
    COCO_IOU_THRESHOLDS,
    average_precision,
    average_precision_from_iou,
    average_precision_per_threshold,
    mean_average_precision,
    mean_iou,
)
from .overlap import overlap_coefficient
from .presence import PresenceScores, presence_scores
from .ranking import SparsificationResult, aurc, auroc, sparsification, spearman_rho

__all__ = [
    "ACC_VARIANTS",
    "AccCounts",
    "COCO_IOU_THRESHOLDS",
    "CalibrationResult",
    "PresenceScores",
    "SparsificationResult",
    "antiuav_acc",
    "antiuav_acc_arrays",
    "antiuav_acc_counts",
    "antiuav_acc_dataset",
    "antiuav_acc_from_iou",
    "auroc",
    "aurc",
    "average_precision",
    "average_precision_from_iou",
    "average_precision_per_threshold",
    "calibration_from_confidence",
    "iou_matrix_xywh",
    "iou_xywh",
    "mean_average_precision",
    "mean_iou",
    "overlap_coefficient",
    "presence_scores",
    "sparsification",
    "spearman_rho",
    "top_label_calibration",
]
