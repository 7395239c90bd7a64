"""Post-processing: decode all anchors, confidence, batched greedy NMS, the selected detection.

Confidence (UAV class only, class index 0) = objectness × b_uav when the evidence head is present
(b from ``Opinion.from_evidence``), else objectness × σ(cls_logit_uav) (for nc = 1 this is the
reference's obj × sigmoid(cls)). Candidates are anchors with confidence > ``conf_thres`` (this
implies objectness > conf_thres, the reference's first filter), at most ``max_nms`` = 30000 of the
most confident per image, then greedy NMS at ``iou_thres`` and at most ``max_det`` survivors.

NMS is written here (the project does not depend on torchvision). ``nms`` is exact greedy NMS
(sort by score, keep a box iff no kept higher-scored box overlaps it with IoU > thres), batched
over images with a padded [B, N] layout, processed in blocks of K sorted boxes: a block is first
suppressed by the already-kept boxes (a compact buffer of at most ``max_det`` per image), then
resolved inside by a fixed-point iteration on its K×K overlap matrix (entry i depends only on
entries before it, so the iteration reaches the unique greedy solution in d ≤ K steps, d = depth
of the suppression chain, usually a handful). Time O(B·N·(K·d + C)) with C the number kept so far
(at most max_det), memory O(B·K·(K + C)); a Python loop over the N/K blocks only, none over boxes
or images. Measured on one CPU thread: 30000 candidates per image with max_det = 300 in ~20 ms.

The selected detection of a frame is the maximum-confidence NMS survivor. Greedy NMS always keeps
the top-scored candidate, so ``select_detection`` reads it by an argmax over candidates without
running NMS (ties: the first anchor in flattened order, as a stable sort would). Anchors are
flattened level by level, each as (anchor, row, column), like YOLOv5's ``view(bs, -1, no)``.

Units: boxes in input pixels (letterboxed network input) unless mapped back with the letterbox
parameters; variances are exp(log_var), predicted in grid units² of the anchor's level, times
stride² → input pixels². σ̂² = mean(var_x/w², var_y/h², var_w/w², var_h/h²) with the predicted w, h
in the same units as the variances, hence unit-free (the same in grid units, input or original
pixels under a uniform scale).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from uavfuse.data.letterbox import scale_boxes_to_original, scale_variances_to_original
from uavfuse.detector.assign import AnchorGeometry
from uavfuse.detector.boxes import box_iou, decode_level, xywh_to_xyxy
from uavfuse.evidential import Opinion

__all__ = [
    "Detections",
    "FlatPredictions",
    "FrameDetections",
    "flatten_predictions",
    "nms",
    "postprocess",
    "select_detection",
    "select_frames",
    "sigma2_from_variances",
]

MAX_NMS = 30000


class FlatPredictions(NamedTuple):
    """All anchors of a batch, flattened over levels: T = Σ_l A·H_l·W_l, fp32.

    box_xywh [B, T, 4] input pixels; obj [B, T] and cls_prob [B, T, nc] probabilities;
    evidence [B, T, 2] or None; var_xywh [B, T, 4] input pixels² or None; conf [B, T].
    """

    box_xywh: Tensor
    obj: Tensor
    cls_prob: Tensor
    evidence: Tensor | None
    var_xywh: Tensor | None
    conf: Tensor


class Detections(NamedTuple):
    """NMS survivors of one image, n rows sorted by confidence (descending).

    boxes [n, 4] xyxy input pixels; conf, obj [n]; evidence [n, 2] or None; log_var [n, 4] or None:
    log of the per-coordinate (x, y, w, h) variance in input pixels².
    """

    boxes: Tensor
    conf: Tensor
    obj: Tensor
    evidence: Tensor | None
    log_var: Tensor | None


class FrameDetections(NamedTuple):
    """Frame-level output of one stream, tensors over the batch B (fp32 unless noted).

    detected bool [B]; box_xywh [B, 4] (NaN when none); objectness, confidence [B] (0 when none);
    evidence [B, 2] (0 when none); belief [B, 2], uncertainty [B] (vacuous b = 0, u = 1 when none);
    sigma2 [B] σ̂² (+inf when none); var_xywh [B, 4] per-coordinate variances (NaN when none).
    Boxes and variances are in original-image pixels (pixels²) when letterbox parameters were
    given, else in input pixels. Without an evidence head, evidence/belief/uncertainty are NaN for
    detected frames (no opinion exists); without a variance head, sigma2 and var_xywh are NaN for
    detected frames.
    """

    detected: Tensor
    box_xywh: Tensor
    objectness: Tensor
    confidence: Tensor
    evidence: Tensor
    belief: Tensor
    uncertainty: Tensor
    sigma2: Tensor
    var_xywh: Tensor


def sigma2_from_variances(var_xywh: Tensor, box_xywh: Tensor) -> Tensor:
    """σ̂² [...] = mean(var_x/w², var_y/h², var_w/w², var_h/h²) from [..., 4] variances and boxes in
    the same units (DESIGN §3); invariant to scaling boxes by k and variances by k²."""
    w2 = box_xywh[..., 2] ** 2
    h2 = box_xywh[..., 3] ** 2
    return (var_xywh[..., 0] / w2 + var_xywh[..., 1] / h2 + var_xywh[..., 2] / w2 + var_xywh[..., 3] / h2) / 4


def flatten_predictions(out, model: AnchorGeometry) -> FlatPredictions:
    """Decode every anchor of ``out`` (DetectorOutput) with ``model.strides`` / ``model.anchors_px``;
    differentiable (``postprocess`` and ``select_detection`` run it without gradients)."""
    boxes, obj, cls, evidence, var = [], [], [], [], []
    for level, raw in enumerate(out.raw):
        raw = raw.float()
        batch = raw.shape[0]
        stride = model.strides[level].to(raw)
        boxes.append(decode_level(raw[..., :4], stride, model.anchors_px[level]).reshape(batch, -1, 4))
        obj.append(torch.sigmoid(raw[..., 4]).reshape(batch, -1))
        cls.append(torch.sigmoid(raw[..., 5:]).reshape(batch, -1, raw.shape[-1] - 5))
        if out.evidence is not None:
            evidence.append(out.evidence[level].float().reshape(batch, -1, 2))
        if out.log_var is not None:
            var.append((out.log_var[level].float().exp() * stride**2).reshape(batch, -1, 4))
    obj_t = torch.cat(obj, 1)
    cls_t = torch.cat(cls, 1)
    evidence_t = torch.cat(evidence, 1) if evidence else None
    if evidence_t is not None:
        conf = obj_t * Opinion.from_evidence(evidence_t).belief[..., 0]
    else:
        conf = obj_t * cls_t[..., 0]
    return FlatPredictions(
        box_xywh=torch.cat(boxes, 1),
        obj=obj_t,
        cls_prob=cls_t,
        evidence=evidence_t,
        var_xywh=torch.cat(var, 1) if var else None,
        conf=conf,
    )


def nms(
    boxes: Tensor,
    scores: Tensor,
    iou_thres: float,
    *,
    valid: Tensor | None = None,
    max_det: int | None = None,
    block: int = 256,
) -> Tensor:
    """Greedy NMS per image: boxes [B, N, 4] xyxy, scores [B, N] → keep bool [B, N] (input order).

    Boxes are visited by descending score (stable: ties in index order); a box is kept iff no
    kept box before it has IoU > ``iou_thres`` with it. ``valid`` [B, N] excludes entries (padding);
    non-finite scores are excluded too. ``max_det`` keeps only the first max_det survivors.
    """
    batch, num = scores.shape
    ok = torch.isfinite(scores) if valid is None else valid & torch.isfinite(scores)
    order = torch.sort(scores.masked_fill(~ok, -math.inf), dim=1, descending=True, stable=True).indices
    sorted_boxes = boxes.gather(1, order[..., None].expand(batch, num, 4))
    keep_sorted = _greedy_sorted(sorted_boxes, ok.gather(1, order), iou_thres, max_det, block)
    return torch.zeros_like(ok).scatter(1, order, keep_sorted)


def _greedy_sorted(boxes: Tensor, cand: Tensor, iou_thres: float, max_det: int | None, block: int) -> Tensor:
    """Greedy NMS over boxes [B, N, 4] already sorted by descending score; cand [B, N] bool."""
    batch, num = cand.shape
    cap = num if max_det is None else min(max_det, num)
    keep = torch.zeros_like(cand)
    kept_boxes = boxes.new_zeros(batch, cap, 4)
    kept_count = torch.zeros(batch, dtype=torch.long, device=boxes.device)
    slots = torch.arange(cap, device=boxes.device)
    for start in range(0, num, block):
        stop = min(start + block, num)
        todo = cand[:, start:stop] & (kept_count < cap)[:, None]
        if not bool(todo.any()):
            if bool((kept_count >= cap).all()):
                break
            continue
        bx = boxes[:, start:stop]
        filled = int(kept_count.max())
        if filled:
            over = box_iou(bx, kept_boxes[:, :filled]) > iou_thres
            todo = todo & ~(over & (slots[:filled] < kept_count[:, None])[:, None, :]).any(-1)
        k = stop - start
        earlier = torch.ones(k, k, dtype=torch.bool, device=boxes.device).tril(-1)  # [i, j]: j before i
        overlap = (box_iou(bx, bx) > iou_thres) & earlier
        kept = todo
        while True:
            nxt = todo & ~(overlap & kept[:, None, :]).any(-1)
            if torch.equal(nxt, kept):
                break
            kept = nxt
        slot = kept_count[:, None] + kept.cumsum(1) - 1
        kept = kept & (slot < cap)
        keep[:, start:stop] = kept
        b, i = kept.nonzero(as_tuple=True)
        kept_boxes[b, slot[b, i]] = bx[b, i]
        kept_count = kept_count + kept.sum(1)
    return keep


@torch.no_grad()
def postprocess(
    out,
    model: AnchorGeometry,
    *,
    conf_thres: float = 0.25,
    iou_thres: float = 0.45,
    max_det: int = 300,
    max_nms: int = MAX_NMS,
) -> list[Detections]:
    """YOLOv5 post-processing of a DetectorOutput → one ``Detections`` per image (module docs)."""
    flat = flatten_predictions(out, model)
    batch, total = flat.conf.shape
    cand = flat.conf > conf_thres
    k = min(int(cand.sum(1).max()) if total else 0, max_nms)
    order = torch.sort(flat.conf.masked_fill(~cand, -math.inf), dim=1, descending=True, stable=True).indices[
        :, :k
    ]
    conf = flat.conf.gather(1, order)
    valid = cand.gather(1, order)
    boxes = xywh_to_xyxy(flat.box_xywh.gather(1, order[..., None].expand(batch, k, 4)))
    keep = _greedy_sorted(boxes, valid, iou_thres, max_det, 256)
    b, i = keep.nonzero(as_tuple=True)
    idx = order[b, i]
    counts = keep.sum(1).tolist()
    fields = {
        "boxes": boxes[b, i],
        "conf": conf[b, i],
        "obj": flat.obj[b, idx],
        "evidence": None if flat.evidence is None else flat.evidence[b, idx],
        "log_var": None if flat.var_xywh is None else flat.var_xywh[b, idx].log(),
    }
    split = {name: (None if v is None else v.split(counts)) for name, v in fields.items()}
    return [
        Detections(**{name: (None if v is None else v[n]) for name, v in split.items()}) for n in range(batch)
    ]


@torch.no_grad()
def select_detection(
    out,
    model: AnchorGeometry,
    *,
    conf_thres: float = 0.25,
    ratio: Tensor | tuple[float, float] | None = None,
    pad: Tensor | tuple[float, float] | None = None,
    orig_shape: tuple[int, int] | None = None,
    lost: Tensor | None = None,
) -> FrameDetections:
    """The frame-level detection of each image: the maximum-confidence NMS survivor.

    ``ratio``/``pad`` ((x, y) pairs, or [B, 2] per image, from ``letterbox``) map the box and the
    variances to original-image pixels; ``orig_shape`` (H, W) also clips the box to the image.
    σ̂² is computed in input pixels before any mapping (module docs). IoU threshold and max_det do
    not change the top survivor, so they are not parameters here. ``lost`` bool [B] marks images that
    never arrived (a dropout): they have no detection.
    """
    flat = flatten_predictions(out, model)
    batch = flat.conf.shape[0]
    cand = flat.conf > conf_thres
    if lost is not None:
        cand &= ~lost.to(cand.device)[:, None]
    detected = cand.any(1)
    best = flat.conf.masked_fill(~cand, -math.inf).argmax(1, keepdim=True)  # [B, 1]
    rows = torch.arange(batch, device=flat.conf.device)
    pick = best[:, 0]
    nan, inf = math.nan, math.inf
    det4 = detected[:, None]
    box = flat.box_xywh[rows, pick]
    objectness = torch.where(detected, flat.obj[rows, pick], 0.0)
    confidence = torch.where(detected, flat.conf[rows, pick], 0.0)
    if flat.evidence is not None:
        evidence = torch.where(det4, flat.evidence[rows, pick], 0.0)
        opinion = Opinion.from_evidence(evidence)
        vacuous = Opinion.vacuous(batch, dtype=evidence.dtype, device=evidence.device)
        belief = torch.where(det4, opinion.belief, vacuous.belief)
        uncertainty = torch.where(detected, opinion.uncertainty, vacuous.uncertainty)
    else:
        evidence = torch.zeros_like(box[:, :2]).masked_fill(det4, nan)
        belief = evidence.clone()
        uncertainty = torch.ones_like(box[:, 0]).masked_fill(detected, nan)
    if flat.var_xywh is not None:
        var = flat.var_xywh[rows, pick]
        sigma2 = torch.where(detected, sigma2_from_variances(var, box), inf)
    else:
        var = torch.full_like(box, nan)
        sigma2 = torch.where(detected, nan, inf)
    if ratio is not None or pad is not None:
        if ratio is None or pad is None:
            raise ValueError("select_detection needs both ratio and pad (or neither)")
        box = scale_boxes_to_original(box, ratio, pad, orig_shape, fmt="xywh")
        var = scale_variances_to_original(var, ratio)
    elif orig_shape is not None:
        box = scale_boxes_to_original(box, (1.0, 1.0), (0.0, 0.0), orig_shape, fmt="xywh")
    return FrameDetections(
        detected=detected,
        box_xywh=torch.where(det4, box, nan),
        objectness=objectness,
        confidence=confidence,
        evidence=evidence,
        belief=belief,
        uncertainty=uncertainty,
        sigma2=sigma2,
        var_xywh=torch.where(det4, var, nan),
    )


@torch.no_grad()
def select_frames(
    out, model: AnchorGeometry, meta: dict[str, Any], conf_thres: float
) -> tuple[FrameDetections, np.ndarray]:
    """Selected detection of every frame of a batch (format of :mod:`uavfuse.data.stream`) from ``out``,
    ``model``'s output on the batch's images.

    Returns the :class:`FrameDetections` with box and variances mapped to original pixels and the box as
    a float64 [B, 4] top-left ``[x, y, w, h]`` array clipped to each frame ``meta["orig_size"]`` (W, H)
    (the GT convention of the labels and of :mod:`uavfuse.metrics`; NaN rows where nothing was detected).
    Frames flagged in ``meta["lost"]`` (when present) have no detection.
    """
    device = out.raw[0].device
    frames = select_detection(
        out,
        model,
        conf_thres=conf_thres,
        ratio=torch.as_tensor(meta["ratio"], dtype=torch.float32, device=device),
        pad=torch.as_tensor(meta["pad"], dtype=torch.float32, device=device),
        lost=torch.as_tensor(meta["lost"]) if "lost" in meta else None,
    )
    center = frames.box_xywh.double().cpu().numpy()
    size = np.asarray(meta["orig_size"], dtype=np.float64)
    x1 = np.clip(center[:, 0] - center[:, 2] / 2, 0, size[:, 0])
    y1 = np.clip(center[:, 1] - center[:, 3] / 2, 0, size[:, 1])
    x2 = np.clip(center[:, 0] + center[:, 2] / 2, 0, size[:, 0])
    y2 = np.clip(center[:, 1] + center[:, 3] / 2, 0, size[:, 1])
    return frames, np.stack((x1, y1, x2 - x1, y2 - y1), axis=1)


@torch.no_grad()
def detect_frames(
    model: AnchorGeometry, images: Tensor, meta: dict[str, Any], conf_thres: float
) -> tuple[FrameDetections, np.ndarray]:
    """:func:`select_frames` on ``model``'s output for ``images`` (normalised, fed channels last)."""
    return select_frames(model(images.contiguous(memory_format=torch.channels_last)), model, meta, conf_thres)
