"""YOLOv5 v7.0 detector with Gaussian box-variance and evidential heads, plus its loss and decoding.

Imports point one way: ``detector`` may import ``uavfuse.evidential``, nothing else of ours.
"""

# --- network, checkpoints, anchors ---------------------------------------------------------------------
from uavfuse.detector.anchors import (
    DEFAULT_ANCHORS_PX,
    AnchorFitness,
    anchor_fitness,
    check_anchor_order,
    default_anchors,
    fit_anchors,
)
from uavfuse.detector.checkpoint import LoadReport, load_yolov5_state_dict
from uavfuse.detector.model import (
    VARIANTS,
    Detect,
    DetectorOutput,
    YOLOv5,
    count_parameters,
    flops,
    fold_for_inference,
    inference_copy,
)

__all__ = [
    "DEFAULT_ANCHORS_PX",
    "VARIANTS",
    "AnchorFitness",
    "Detect",
    "DetectorOutput",
    "LoadReport",
    "YOLOv5",
    "anchor_fitness",
    "check_anchor_order",
    "count_parameters",
    "default_anchors",
    "fit_anchors",
    "flops",
    "fold_for_inference",
    "inference_copy",
    "load_yolov5_state_dict",
]

# --- boxes, assignment, loss, post-processing, device: extend with `__all__ += [...]` ---------------
from uavfuse.detector.assign import AnchorGeometry, Assignment, build_targets, validate_targets  # noqa: E402
from uavfuse.detector.boxes import (  # noqa: E402
    box_iou,
    ciou,
    decode_level,
    decode_wh,
    decode_xy,
    xywh_to_xyxy,
    xyxy_to_xywh,
)
from uavfuse.detector.device import resolve_device  # noqa: E402
from uavfuse.detector.loss import (  # noqa: E402
    COMPONENTS,
    STAGE_COMPONENTS,
    DetectionLoss,
    EvidentialSamples,
    LossConfig,
    select_evidential_anchors,
)
from uavfuse.detector.postprocess import (  # noqa: E402
    Detections,
    FlatPredictions,
    FrameDetections,
    detect_frames,
    flatten_predictions,
    nms,
    postprocess,
    select_detection,
    select_frames,
    sigma2_from_variances,
)

__all__ += [
    "COMPONENTS",
    "STAGE_COMPONENTS",
    "AnchorGeometry",
    "Assignment",
    "DetectionLoss",
    "LossConfig",
    "Detections",
    "EvidentialSamples",
    "FlatPredictions",
    "FrameDetections",
    "box_iou",
    "build_targets",
    "ciou",
    "decode_level",
    "decode_wh",
    "decode_xy",
    "detect_frames",
    "flatten_predictions",
    "nms",
    "postprocess",
    "resolve_device",
    "select_detection",
    "select_frames",
    "select_evidential_anchors",
    "sigma2_from_variances",
    "validate_targets",
    "xywh_to_xyxy",
    "xyxy_to_xywh",
]
