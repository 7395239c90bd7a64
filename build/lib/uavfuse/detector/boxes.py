"""Box maths: xywh/xyxy conversions, YOLOv5 v7.0 decoding, pairwise IoU and CIoU.

Conventions (every function): boxes live in the last dimension, ``xywh`` = (centre x, centre y,
width, height), ``xyxy`` = (x1, y1, x2, y2), continuous coordinates with no +1 convention; any
leading batch shape broadcasts. The unit is whatever the caller passes in (input pixels or grid
cells of one level); the functions never mix units.

Decoding follows YOLOv5 v7.0: for a raw prediction ``t`` at cell (i, j) of a level with stride s
and anchor (a_w, a_h) in pixels,
``cx = (2σ(t_x) − 0.5 + i)·s``, ``cy = (2σ(t_y) − 0.5 + j)·s``, ``w = (2σ(t_w))²·a_w``,
``h = (2σ(t_h))²·a_h`` (pixels of the network input).

Written here rather than taken from torchvision because the project does not depend on it, and
because CIoU has to follow the reference's exact formula (eps placement, α without gradient).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "box_iou",
    "ciou",
    "decode_level",
    "decode_wh",
    "decode_xy",
    "xywh_to_xyxy",
    "xyxy_to_xywh",
]


def xywh_to_xyxy(boxes: Tensor) -> Tensor:
    """(cx, cy, w, h) → (x1, y1, x2, y2), any leading shape, same dtype."""
    xy, wh = boxes[..., :2], boxes[..., 2:4]
    return torch.cat((xy - wh / 2, xy + wh / 2), dim=-1)


def xyxy_to_xywh(boxes: Tensor) -> Tensor:
    """(x1, y1, x2, y2) → (cx, cy, w, h), any leading shape, same dtype."""
    p1, p2 = boxes[..., :2], boxes[..., 2:4]
    return torch.cat(((p1 + p2) / 2, p2 - p1), dim=-1)


def decode_xy(t_xy: Tensor) -> Tensor:
    """Centre offset from the cell's top-left corner, in grid units: 2σ(t) − 0.5 ∈ (−0.5, 1.5)."""
    return torch.sigmoid(t_xy) * 2 - 0.5


def decode_wh(t_wh: Tensor, anchor_wh: Tensor) -> Tensor:
    """Box size (2σ(t))²·anchor ∈ (0, 4·anchor), in the units of ``anchor_wh`` (broadcasts)."""
    return (torch.sigmoid(t_wh) * 2) ** 2 * anchor_wh


def decode_level(raw_xywh: Tensor, stride: float | Tensor, anchors_px: Tensor) -> Tensor:
    """Decode one level's raw box channels to boxes in input pixels.

    raw_xywh: [B, A, H, W, 4] raw (t_x, t_y, t_w, t_h); anchors_px: [A, 2] anchor (w, h) in pixels;
    stride: pixels per cell. Returns [B, A, H, W, 4] (cx, cy, w, h) in input pixels, dtype of
    ``raw_xywh`` (pass fp32 for fp32 results).
    """
    _, num_anchors, height, width, _ = raw_xywh.shape
    ys = torch.arange(height, device=raw_xywh.device, dtype=raw_xywh.dtype)
    xs = torch.arange(width, device=raw_xywh.device, dtype=raw_xywh.dtype)
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1)  # [H, W, 2] as (x, y)
    xy = (decode_xy(raw_xywh[..., :2]) + grid) * stride
    anchors = anchors_px.to(raw_xywh).view(1, num_anchors, 1, 1, 2)
    wh = decode_wh(raw_xywh[..., 2:4], anchors)
    return torch.cat((xy, wh), dim=-1)


def box_iou(boxes1: Tensor, boxes2: Tensor) -> Tensor:
    """Pairwise IoU of xyxy boxes: [..., N, 4] × [..., M, 4] → [..., N, M].

    Zero-area pairs (union 0) get IoU 0; no epsilon enters non-degenerate values.
    """
    a = boxes1[..., :, None, :]
    b = boxes2[..., None, :, :]
    iw = (torch.minimum(a[..., 2], b[..., 2]) - torch.maximum(a[..., 0], b[..., 0])).clamp(min=0)
    ih = (torch.minimum(a[..., 3], b[..., 3]) - torch.maximum(a[..., 1], b[..., 1])).clamp(min=0)
    inter = iw * ih
    area1 = (boxes1[..., 2] - boxes1[..., 0]) * (boxes1[..., 3] - boxes1[..., 1])
    area2 = (boxes2[..., 2] - boxes2[..., 0]) * (boxes2[..., 3] - boxes2[..., 1])
    union = area1[..., :, None] + area2[..., None, :] - inter
    return torch.where(union > 0, inter / torch.where(union > 0, union, 1), 0)


def ciou(box1: Tensor, box2: Tensor, *, eps: float = 1e-7) -> Tensor:
    """Complete IoU of xywh boxes, elementwise over the broadcast leading shape → [...].

    CIoU = IoU − ρ²/c² − α·v with ρ the centre distance, c the diagonal of the smallest enclosing
    box, v = 4/π²·(atan(w₂/h₂) − atan(w₁/h₁))² and α = v / (v − IoU + 1 + eps) held constant for
    the gradient (YOLOv5 v7.0 ``bbox_iou(..., CIoU=True)``). eps enters the union and c² as in the
    reference; heights are clamped at eps inside the aspect ratio and α's denominator at eps, so
    zero-size boxes and exact matches stay finite (the reference gives NaN for the latter).
    Range (−1.5, 1]; 1 only for identical boxes (up to eps).
    """
    x1, y1, w1, h1 = box1.unbind(-1)
    x2, y2, w2, h2 = box2.unbind(-1)
    b1x1, b1x2, b1y1, b1y2 = x1 - w1 / 2, x1 + w1 / 2, y1 - h1 / 2, y1 + h1 / 2
    b2x1, b2x2, b2y1, b2y2 = x2 - w2 / 2, x2 + w2 / 2, y2 - h2 / 2, y2 + h2 / 2
    inter = (torch.minimum(b1x2, b2x2) - torch.maximum(b1x1, b2x1)).clamp(min=0) * (
        torch.minimum(b1y2, b2y2) - torch.maximum(b1y1, b2y1)
    ).clamp(min=0)
    union = w1 * h1 + w2 * h2 - inter + eps
    iou = inter / union
    cw = torch.maximum(b1x2, b2x2) - torch.minimum(b1x1, b2x1)
    ch = torch.maximum(b1y2, b2y2) - torch.minimum(b1y1, b2y1)
    c2 = cw**2 + ch**2 + eps
    rho2 = (x2 - x1) ** 2 + (y2 - y1) ** 2
    v = (4 / math.pi**2) * (torch.atan(w2 / h2.clamp(min=eps)) - torch.atan(w1 / h1.clamp(min=eps))) ** 2
    with torch.no_grad():
        # ≥ v + eps in exact arithmetic (IoU ≤ 1); the clamp only undoes rounding, where an exact
        # match (v = 0, IoU rounded above 1) would otherwise give 0/0
        alpha = v / (v - iou + (1 + eps)).clamp(min=eps)
    return iou - (rho2 / c2 + v * alpha)
