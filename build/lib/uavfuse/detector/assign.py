"""YOLOv5 v7.0 target assignment (``ComputeLoss.build_targets``), vectorised over targets.

Targets: Tensor[M, 6] = (image_index, class, cx, cy, w, h), boxes in pixels of the (letterboxed)
network input. Per level with stride s, a target is matched to every anchor whose size ratio
passes ``max(r, 1/r) < anchor_t`` on both axes (r = target wh / anchor wh), and to up to two
neighbouring cells besides its own: with g = 0.5 and the target centre (gx, gy) in grid units,
the left cell when ``gx mod 1 < g and gx > 1``, the upper when ``gy mod 1 < g and gy > 1``, the
right when ``(W − gx) mod 1 < g and W − gx > 1``, the lower likewise with H. Cell indices are
truncated toward zero and clamped into the grid; the regression target is the centre offset from
the (clamped) cell plus the size, in grid units — all as the reference. Rows come out in the
reference's order (offset group, then anchor, then target).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple, Protocol

import torch
from torch import Tensor

from uavfuse.errors import DatasetError

__all__ = ["AnchorGeometry", "Assignment", "build_targets", "validate_targets"]

# Offsets (in cells, times g) of the own cell and the left, upper, right and lower neighbours.
_OFFSETS = ((0, 0), (1, 0), (0, 1), (-1, 0), (0, -1))


class AnchorGeometry(Protocol):
    """What the loss and post-processing read from a detector: strides [L] and anchors [L, A, 2]
    in input pixels, and the number of classes."""

    strides: Tensor
    anchors_px: Tensor
    num_classes: int


class Assignment(NamedTuple):
    """Positive anchors of one level, P rows; index with ``pred[image, anchor, gj, gi]``.

    image, anchor, gj (row), gi (column), cls, target (row of the targets tensor): long [P].
    box: float [P, 4] = (gx − gi, gy − gj, gw, gh), grid units of this level.
    anchor_wh: float [P, 2], the matched anchor in grid units of this level.
    """

    image: Tensor
    anchor: Tensor
    gj: Tensor
    gi: Tensor
    box: Tensor
    anchor_wh: Tensor
    cls: Tensor
    target: Tensor


def validate_targets(targets: Tensor, *, batch_size: int, num_classes: int) -> None:
    """Raise DatasetError unless targets is a finite [M, 6] tensor with integer image indices in
    [0, batch_size), integer classes in [0, num_classes) and sizes ≥ 0."""
    if targets.ndim != 2 or targets.shape[1] != 6:
        raise DatasetError(
            f"targets must have shape [M, 6] = (image, class, cx, cy, w, h); got {tuple(targets.shape)}"
        )
    if targets.shape[0] == 0:
        return
    img, cls = targets[:, 0], targets[:, 1]
    checks = torch.stack(
        (
            ~torch.isfinite(targets).all(),
            ((img != img.round()) | (img < 0) | (img >= batch_size)).any(),
            ((cls != cls.round()) | (cls < 0) | (cls >= num_classes)).any(),
            (targets[:, 4:6] < 0).any(),
        )
    ).tolist()
    messages = (
        "targets contain NaN or inf",
        f"target image indices must be integers in [0, {batch_size})",
        f"target classes must be integers in [0, {num_classes})",
        "target widths and heights must be >= 0",
    )
    problems = [m for bad, m in zip(checks, messages, strict=True) if bad]
    if problems:
        raise DatasetError("; ".join(problems))


def build_targets(
    targets: Tensor,
    grid_shapes: Sequence[tuple[int, int]],
    strides: Tensor,
    anchors_px: Tensor,
    *,
    anchor_t: float = 4.0,
    g: float = 0.5,
) -> list[Assignment]:
    """Assign targets [M, 6] (input pixels) to anchors of every level; one Assignment per level.

    grid_shapes: (H_l, W_l) per level; strides: [L] pixels; anchors_px: [L, A, 2] pixels.
    Targets are assumed valid (see ``validate_targets``); zero-size ones fail the ratio rule.
    """
    device = targets.device
    targets = targets.float()
    num_anchors = anchors_px.shape[1]
    num_targets = targets.shape[0]
    offsets = torch.tensor(_OFFSETS, device=device, dtype=torch.float32) * g  # [5, 2]
    anchor_idx = (
        torch.arange(num_anchors, device=device).view(num_anchors, 1).expand(num_anchors, num_targets)
    )
    target_idx = (
        torch.arange(num_targets, device=device).view(1, num_targets).expand(num_anchors, num_targets)
    )
    out = []
    for level, (height, width) in enumerate(grid_shapes):
        stride = float(strides[level])
        anchors = anchors_px[level].to(device=device, dtype=torch.float32) / stride  # [A, 2] grid units
        gxy = (targets[:, 2:4] / stride).expand(num_anchors, num_targets, 2)
        gwh = (targets[:, 4:6] / stride).expand(num_anchors, num_targets, 2)
        ratio = gwh / anchors[:, None, :]
        match = torch.maximum(ratio, 1 / ratio).amax(dim=2) < anchor_t  # [A, M]
        gxy, gwh = gxy[match], gwh[match]
        a, t = anchor_idx[match], target_idx[match]
        size = torch.tensor((width, height), device=device, dtype=torch.float32)
        gxi = size - gxy
        left, up = ((gxy % 1 < g) & (gxy > 1)).T
        right, down = ((gxi % 1 < g) & (gxi > 1)).T
        use = torch.stack((torch.ones_like(left), left, up, right, down))  # [5, P0]
        group, row = use.nonzero(as_tuple=True)  # group-major, as the reference's repeat()[mask]
        gxy, gwh, a, t = gxy[row], gwh[row], a[row], t[row]
        gij = (gxy - offsets[group]).long()
        gi = gij[:, 0].clamp(0, width - 1)
        gj = gij[:, 1].clamp(0, height - 1)
        cell = torch.stack((gi, gj), dim=1).float()
        out.append(
            Assignment(
                image=targets[t, 0].long(),
                anchor=a,
                gj=gj,
                gi=gi,
                box=torch.cat((gxy - cell, gwh), dim=1),
                anchor_wh=anchors[a],
                cls=targets[t, 1].long(),
                target=t,
            )
        )
    return out
