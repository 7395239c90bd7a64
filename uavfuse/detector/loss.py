"""Detection loss: YOLOv5 v7.0 box/objectness/class terms + Gaussian box NLL + EDL evidence loss.

``DetectionLoss(out, targets, kl_weight=...)`` → (total, components). ``targets`` [M, 6] =
(image, class, cx, cy, w, h) in input pixels; predictions are cast to fp32.

YOLOv5 part (as ``utils/loss.py`` ComputeLoss, v7.0): positives from ``build_targets``; per level,
box = mean(1 − CIoU) over positives; objectness BCE over all anchors against
``CIoU.detach().clamp(0)`` at the positives (gr = 1; where several targets share an anchor the
largest value is used — the reference's last write is order-dependent); class BCE against one-hot
targets over positives, only if nc > 1. Levels are summed, objectness weighted by the reference's
balance ([4.0, 1.0, 0.4] for 3 levels, else the first L of [4.0, 1.0, 0.25, 0.06, 0.02]). Weights
are the hyperparameters scaled as the reference's train.py: box·3/L, obj·(img_size/640)²·3/L,
cls·(nc/80)·3/L, with img_size the long side of the network input (inferred from the level-0 grid
unless given).

Gaussian NLL (var, DESIGN §3): at every positive, target = the assigned box (gx − gi, gy − gj, gw,
gh) and mean = the decoded prediction (2σ(t_xy) − 0.5, (2σ(t_wh))²·anchor), both in grid units of
that level; ``log_var`` is log σ² of those four coordinates in grid units² of that level (×stride²
gives input pixels², as ``postprocess`` does). The mean over all positives of all levels of
``gaussian_nll`` (per box: Σ over the four coordinates), gradients reaching both μ and log σ². It
has no ½ log 2π constant and is unbounded below, so var (and the total) may be negative.
A batch without positives gives var = 0 with a zero gradient on log σ² (kept on the graph, so
the Gaussian head warm-up, where only the variance head trains, still takes its step).
σ̂² normalises var_x, var_w by w² and var_y, var_h by h² with w, h in the same units, so it does not
depend on the level or the pixel scale.

EDL (evi): the evidential head needs both classes. Trained anchors per image: every positive anchor
(deduplicated) labelled uav (0) — background (1) if it only matches targets of other classes when
nc > 1 — plus ``neg_ratio`` = 3 negatives per positive labelled background. Negatives are anchors that
are not positive and whose decoded box overlaps no target of the image with IoU > ``ignore_iou`` = 0.5
(an anchor that already frames the drone is not evidence for background); a share
``hard_fraction`` = 0.5 (rounded up) are the eligible anchors with the highest objectness, the rest
drawn uniformly among the remaining eligible ones. A frame without targets contributes negatives
only: ``neg_ratio`` × the mean positive count of the batch's target frames (rounded up; 3 when the
batch has no target at all). Classes are balanced by a class-weighted mean: the mean EDL loss of the
uav samples and that of the background samples, averaged over the classes present.

Total = batch size × (sum of the enabled, weighted components), as the reference; the returned
components are the weighted values without the batch factor, detached (0 when disabled). Stages
enable components by name: :data:`STAGE_COMPONENTS`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from uavfuse.detector.assign import AnchorGeometry, Assignment, build_targets, validate_targets
from uavfuse.detector.boxes import box_iou, ciou, decode_level, decode_wh, decode_xy, xywh_to_xyxy
from uavfuse.errors import ConfigError
from uavfuse.evidential import edl_loss, gaussian_nll

__all__ = [
    "COMPONENTS",
    "STAGE_COMPONENTS",
    "DetectionLoss",
    "EvidentialSamples",
    "select_evidential_anchors",
]

COMPONENTS = ("box", "obj", "cls", "var", "evi")
STAGE_COMPONENTS: dict[str, tuple[str, ...]] = {
    "baseline": ("box", "obj", "cls"),
    "gaussian": ("box", "obj", "cls", "var"),
    "evidential": ("evi",),
}
UAV, BACKGROUND = 0, 1
# Positives assumed per target frame when a batch has none (centre cell + 2 neighbours, one anchor).
_FALLBACK_POSITIVES = 3


def _reference_balance(num_levels: int) -> list[float]:
    return [4.0, 1.0, 0.4] if num_levels == 3 else [4.0, 1.0, 0.25, 0.06, 0.02][:num_levels]


class EvidentialSamples(NamedTuple):
    """Anchors that train the evidential head: image, flat anchor index (levels concatenated, each
    (anchor, row, column)), label (0 uav, 1 background); long [N] each, positives first."""

    image: Tensor
    anchor: Tensor
    label: Tensor


def select_evidential_anchors(
    assignments: Sequence[Assignment],
    grid_shapes: Sequence[tuple[int, int]],
    num_anchors: int,
    obj_logits: Tensor,
    boxes_xyxy: Tensor,
    targets: Tensor,
    *,
    neg_ratio: int = 3,
    hard_fraction: float = 0.5,
    ignore_iou: float = 0.5,
    generator: torch.Generator | None = None,
) -> EvidentialSamples:
    """Positives and sampled negatives for the EDL loss (module docs).

    obj_logits [B, T] and boxes_xyxy [B, T, 4] (input pixels) cover all anchors in flat order;
    targets [M, 6] input pixels. The random share uses ``generator`` (None: the global RNG).
    """
    batch, total = obj_logits.shape
    device = obj_logits.device
    sizes = [num_anchors * h * w for h, w in grid_shapes]
    starts = [sum(sizes[:i]) for i in range(len(sizes))]
    flat = torch.cat(
        [
            s + (a.anchor * h + a.gj) * w + a.gi
            for s, a, (h, w) in zip(starts, assignments, grid_shapes, strict=True)
        ]
    )
    image = torch.cat([a.image for a in assignments])
    is_uav = torch.cat([a.cls for a in assignments]) == UAV
    keys, inverse = torch.unique(image * total + flat, return_inverse=True)
    uav_votes = torch.zeros(keys.numel(), dtype=torch.long, device=device).index_add_(
        0, inverse, is_uav.long()
    )
    pos_image, pos_anchor = keys // total, keys % total
    pos_label = torch.where(uav_votes > 0, UAV, BACKGROUND)

    positives = torch.bincount(pos_image, minlength=batch)
    has = positives > 0
    mean_pos = torch.ceil(positives.sum() / has.sum().clamp(min=1))
    fallback = torch.where(has.any(), mean_pos, torch.tensor(float(_FALLBACK_POSITIVES), device=device))
    n_neg = neg_ratio * torch.where(has, positives, fallback.long())
    n_hard = torch.ceil(n_neg * hard_fraction).long()
    n_rand = n_neg - n_hard

    eligible = torch.ones(batch, total, dtype=torch.bool, device=device)
    eligible[pos_image, pos_anchor] = False
    if targets.shape[0] and ignore_iou < 1:
        gt, gt_valid = _targets_per_image(targets, batch)
        iou = box_iou(boxes_xyxy, gt).masked_fill(~gt_valid[:, None, :], 0)
        eligible &= ~(iou > ignore_iou).any(-1)

    hard = _take_top(obj_logits.masked_fill(~eligible, -math.inf), n_hard)
    noise = torch.rand(batch, total, generator=generator, device=device)
    rand = _take_top(noise.masked_fill(~eligible | hard, -math.inf), n_rand)
    neg_image, neg_anchor = (hard | rand).nonzero(as_tuple=True)
    return EvidentialSamples(
        image=torch.cat((pos_image, neg_image)),
        anchor=torch.cat((pos_anchor, neg_anchor)),
        label=torch.cat((pos_label, torch.full_like(neg_image, BACKGROUND))),
    )


def _take_top(key: Tensor, count: Tensor) -> Tensor:
    """Mask [B, T] of the ``count[b]`` largest finite entries of each row of ``key``."""
    k = min(int(count.max()) if count.numel() else 0, key.shape[1])
    mask = torch.zeros_like(key, dtype=torch.bool)
    if k == 0:
        return mask
    values, index = key.topk(k, dim=1)
    chosen = (torch.arange(k, device=key.device) < count[:, None]) & torch.isfinite(values)
    return mask.scatter(1, index, chosen)


def _targets_per_image(targets: Tensor, batch: int) -> tuple[Tensor, Tensor]:
    """Targets [M, 6] → padded xyxy boxes [B, Mmax, 4] and validity [B, Mmax]."""
    image = targets[:, 0].long()
    order = torch.sort(image, stable=True).indices
    image = image[order]
    counts = torch.bincount(image, minlength=batch)
    first = torch.cumsum(counts, 0) - counts
    rank = torch.arange(image.numel(), device=targets.device) - first[image]
    width = int(counts.max())
    boxes = targets.new_zeros(batch, width, 4)
    valid = torch.zeros(batch, width, dtype=torch.bool, device=targets.device)
    boxes[image, rank] = xywh_to_xyxy(targets[order, 2:6].float())
    valid[image, rank] = True
    return boxes, valid


@dataclass
class LossConfig:
    """Loss weights and EDL sampling of :class:`DetectionLoss` (YOLOv5's hyp names; DESIGN.md §3):
    ``box``, ``obj``, ``cls`` (λ_box 0.05, λ_obj 1.0, λ_cls 0.5 at 3 levels and 80 classes, rescaled like
    YOLOv5), ``var`` (λ_var of the Gaussian NLL), ``evi`` (λ_evi of the EDL loss), ``edl_form``
    (log | digamma | mse), ``neg_ratio`` background anchors per positive, ``hard_fraction`` of them the
    hardest, ``ignore_iou`` (no background anchor above this IoU with a target), ``anchor_t`` (YOLOv5's
    anchor-matching ratio)."""

    box: float = 0.05
    obj: float = 1.0
    cls: float = 0.5
    var: float = 0.1
    evi: float = 1.0
    edl_form: str = "log"
    neg_ratio: int = 3
    hard_fraction: float = 0.5
    ignore_iou: float = 0.5
    anchor_t: float = 4.0


class DetectionLoss(nn.Module):
    """The detector's training loss (module docs); build with :meth:`from_model`.

    strides [L] and anchors_px [L, A, 2] in input pixels; ``components`` ⊆ :data:`COMPONENTS`.
    Weights: box 0.05, obj 1.0, cls 0.5 (before the reference's scaling), var λ_var = 0.1,
    evi λ_evi = 1.0. ``img_size`` (pixels) fixes the objectness scaling; None infers it per call.
    ``generator`` (for the random negatives; None: the global RNG) must be on the predictions' device.
    """

    def __init__(
        self,
        strides: Tensor,
        anchors_px: Tensor,
        num_classes: int,
        *,
        components: Iterable[str] = STAGE_COMPONENTS["baseline"],
        img_size: int | None = None,
        config: LossConfig | None = None,
        balance: Sequence[float] | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        config = LossConfig() if config is None else config
        box_weight, obj_weight, cls_weight = config.box, config.obj, config.cls
        var_weight, evi_weight, edl_form = config.var, config.evi, config.edl_form
        neg_ratio, hard_fraction, ignore_iou = config.neg_ratio, config.hard_fraction, config.ignore_iou
        anchor_t = config.anchor_t
        self.components = tuple(components)
        unknown = [c for c in self.components if c not in COMPONENTS]
        if unknown or not self.components:
            raise ConfigError(
                f"loss components must be a non-empty subset of {COMPONENTS}, got {self.components}"
            )
        strides = torch.as_tensor(strides, dtype=torch.float32).flatten()
        anchors_px = torch.as_tensor(anchors_px, dtype=torch.float32)
        if anchors_px.ndim != 3 or anchors_px.shape[0] != strides.numel() or anchors_px.shape[2] != 2:
            raise ConfigError(
                f"anchors_px must be [L, A, 2] with L = {strides.numel()} strides, "
                f"got {tuple(anchors_px.shape)}"
            )
        num_levels = strides.numel()
        self.balance = list(balance) if balance is not None else _reference_balance(num_levels)
        if len(self.balance) != num_levels:
            raise ConfigError(f"balance needs one weight per level ({num_levels}), got {self.balance}")
        if not 0 <= hard_fraction <= 1 or neg_ratio < 0:
            raise ConfigError(
                f"need 0 <= hard_fraction <= 1 and neg_ratio >= 0, got {hard_fraction}, {neg_ratio}"
            )
        self.register_buffer("strides", strides, persistent=False)
        self.register_buffer("anchors_px", anchors_px, persistent=False)
        self.num_classes = int(num_classes)
        self.img_size = img_size
        self.anchor_t = anchor_t
        self.box_weight = box_weight * 3 / num_levels
        self.obj_weight_640 = obj_weight * 3 / num_levels
        self.cls_weight = cls_weight * self.num_classes / 80 * 3 / num_levels
        self.var_weight = var_weight
        self.evi_weight = evi_weight
        self.edl_form = edl_form
        self.neg_ratio = int(neg_ratio)
        self.hard_fraction = hard_fraction
        self.ignore_iou = ignore_iou
        self.generator = generator

    @classmethod
    def from_model(cls, model: AnchorGeometry, **kwargs) -> DetectionLoss:
        """Loss for ``model`` (reads strides, anchors_px, num_classes); kwargs as the constructor."""
        return cls(model.strides.detach(), model.anchors_px.detach(), model.num_classes, **kwargs)

    def forward(
        self, out, targets: Tensor, *, kl_weight: float | None = None
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """``out``: DetectorOutput; targets [M, 6] input pixels; kl_weight required when "evi" is on.

        Returns (total 0-d fp32 tensor, {box, obj, cls, var, evi}: detached 0-d tensors).
        """
        on = set(self.components)
        raw = [r.float() for r in out.raw]
        if len(raw) != self.strides.numel():
            raise ValueError(f"expected {self.strides.numel()} output levels, got {len(raw)}")
        if "var" in on and out.log_var is None:
            raise ConfigError("loss component 'var' needs the Gaussian head (out.log_var is None)")
        if "evi" in on and out.evidence is None:
            raise ConfigError("loss component 'evi' needs the evidential head (out.evidence is None)")
        if "evi" in on and kl_weight is None:
            raise ConfigError("loss component 'evi' needs kl_weight (annealed by the caller)")
        batch = raw[0].shape[0]
        grids = [(r.shape[2], r.shape[3]) for r in raw]
        targets = targets.to(raw[0].device)
        validate_targets(targets, batch_size=batch, num_classes=self.num_classes)
        assignments = build_targets(targets, grids, self.strides, self.anchors_px, anchor_t=self.anchor_t)
        zero = raw[0].new_zeros(())
        parts = dict.fromkeys(COMPONENTS, zero)
        if on & {"box", "obj", "cls", "var"}:
            parts.update(self._yolo_terms(raw, out.log_var if "var" in on else None, assignments, on))
        if "evi" in on:
            parts["evi"] = self.evi_weight * self._evidential_term(
                raw, out.evidence, assignments, targets, kl_weight
            )
        total = batch * sum(parts[c] for c in COMPONENTS if c in on)
        return total, {c: parts[c].detach() for c in COMPONENTS}

    def _yolo_terms(
        self, raw: list[Tensor], log_var: list[Tensor] | None, assignments: list[Assignment], on: set[str]
    ) -> dict[str, Tensor]:
        lbox = lobj = lcls = raw[0].new_zeros(())
        var_t, var_mu, var_lv = [], [], []
        for level, (pred, a) in enumerate(zip(raw, assignments, strict=True)):
            tobj = torch.zeros(pred.shape[:4], dtype=pred.dtype, device=pred.device)
            if a.image.numel():
                ps = pred[a.image, a.anchor, a.gj, a.gi]
                pbox = torch.cat((decode_xy(ps[:, :2]), decode_wh(ps[:, 2:4], a.anchor_wh)), dim=1)
                overlap = ciou(pbox, a.box)
                lbox = lbox + (1 - overlap).mean()
                flat = ((a.image * pred.shape[1] + a.anchor) * pred.shape[2] + a.gj) * pred.shape[3] + a.gi
                tobj = (
                    tobj.flatten()
                    .scatter_reduce(0, flat, overlap.detach().clamp(min=0), "amax")
                    .view_as(tobj)
                )
                if self.num_classes > 1:
                    onehot = F.one_hot(a.cls, self.num_classes).to(ps.dtype)
                    lcls = lcls + F.binary_cross_entropy_with_logits(ps[:, 5:], onehot)
                if log_var is not None:
                    var_t.append(a.box)
                    var_mu.append(pbox)
                    var_lv.append(log_var[level].float()[a.image, a.anchor, a.gj, a.gi])
            if "obj" in on:
                lobj = lobj + self.balance[level] * F.binary_cross_entropy_with_logits(pred[..., 4], tobj)
        img_size = self.img_size
        if img_size is None:
            img_size = max(raw[0].shape[2], raw[0].shape[3]) * float(self.strides[0])
        parts = {
            "box": self.box_weight * lbox,
            "obj": self.obj_weight_640 * (img_size / 640) ** 2 * lobj,
            "cls": self.cls_weight * lcls,
        }
        if log_var is not None:
            if var_t:
                nll = gaussian_nll(torch.cat(var_t), torch.cat(var_mu), torch.cat(var_lv))
            else:  # zero, but on the variance head's graph: its warm-up (nothing else trains) still steps
                nll = sum(lv.float().sum() for lv in log_var) * 0.0
            parts["var"] = self.var_weight * nll
        return {k: v for k, v in parts.items() if k in on}

    def _evidential_term(
        self,
        raw: list[Tensor],
        evidence: list[Tensor],
        assignments: list[Assignment],
        targets: Tensor,
        kl_weight: float,
    ) -> Tensor:
        batch = raw[0].shape[0]
        with torch.no_grad():
            obj = torch.cat([r[..., 4].reshape(batch, -1) for r in raw], 1)
            boxes = torch.cat(
                [
                    xywh_to_xyxy(decode_level(r[..., :4], self.strides[i], self.anchors_px[i])).reshape(
                        batch, -1, 4
                    )
                    for i, r in enumerate(raw)
                ],
                1,
            )
            samples = select_evidential_anchors(
                assignments,
                [(r.shape[2], r.shape[3]) for r in raw],
                self.anchors_px.shape[1],
                obj,
                boxes,
                targets,
                neg_ratio=self.neg_ratio,
                hard_fraction=self.hard_fraction,
                ignore_iou=self.ignore_iou,
                generator=self.generator,
            )
        flat_evidence = torch.cat([e.float().reshape(batch, -1, 2) for e in evidence], 1)
        per_sample = edl_loss(
            flat_evidence[samples.image, samples.anchor],
            samples.label,
            kl_weight=float(kl_weight),
            form=self.edl_form,
            reduction="none",
        )
        class_means = []
        for label in (UAV, BACKGROUND):
            mask = samples.label == label
            class_means.append((per_sample * mask).sum() / mask.sum().clamp(min=1))
        present = torch.stack([(samples.label == label).any() for label in (UAV, BACKGROUND)])
        return (torch.stack(class_means) * present).sum() / present.sum().clamp(min=1)
