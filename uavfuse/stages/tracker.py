"""Tracker stages (the study's appendix): SiamCAR training, then the Gaussian head, then the evidential head.

One LightningModule, four phases (``TrackerStageConfig.phase``), each trained on template/search pairs
(:class:`uavfuse.tracker.pairs.TrackingPairs`, uint8 batches normalised here as the detector's input):

- ``siamcar``: the towers, the cls / centerness / box convs and the neck (``fuse``, and SiamCAR's adjust
  layers on ``resnet50``) train on the SiamCAR loss (:func:`uavfuse.tracker.loss.siamcar_loss`, λ₁ = 1,
  λ₂ = 3); the backbone trains too only with ``train_backbone`` — the detector's layers whole, or SiamCAR's
  layers 2–4 (its ``TRAIN_LAYERS``) — from epoch ``backbone_from_epoch`` on, at ``backbone_lr_scale`` × the
  learning rate (SiamCAR: from epoch 10 at 0.1×);
- ``gaussian``: only the variance head trains, on λ_var · NLL (:func:`uavfuse.tracker.loss.gaussian_loss`);
- ``evidential``: only the evidence head trains, on the balanced EDL loss
  (:func:`uavfuse.tracker.loss.evidential_loss`) with the KL weight annealed linearly from 0 to 1 over the
  first ``kl_anneal_fraction`` of the steps (the appendix: over the first 10 of 40 epochs);
- ``verify``: only the verification head trains (:mod:`uavfuse.tracker.verify`), on the EDL loss of one
  positive (the true box's crop in the search image) and one negative (a drifted box's) per pair, the
  template's crop being the template image itself (it is the box's context crop), KL annealed as above.

Frozen parts keep batch norm in eval mode. Optimiser and learning rate: ``optim``, an
:class:`~uavfuse.stages.common.OptimConfig` applied per optimizer step as the detector stages do
(:class:`~uavfuse.stages.common.StepSchedule`), over two groups — the phase's modules at ``lr0``, the
backbone layers at ``lr0 * backbone_lr_scale`` — both with ``weight_decay`` on every parameter. By default
(:func:`~uavfuse.stages.configs.tracker_optim`) SGD with classical momentum (``sgd_classic``, momentum 0.9,
weight decay 1e-4 as the appendix; ``adam`` for the verification head, which trains reliably with it,
SGD's ReLU evidence often dying), cosine-annealed to 1 % (``lrf``) over the steps without warm-up
(``optim.warmup_*`` would ramp both groups from 0); ``decay: constant``, or ``siamcar`` — SiamCAR's, per
epoch: a geometric warm-up from lr / 5 over the first 5 epochs, then log-spaced from lr down to
``lr * lrf`` (SiamCAR's 0.001 → 0.005, then 0.005 → 0.0005 with ``lrf`` 0.1). Length: ``max_steps``, or
``epochs`` of ``pairs_per_epoch`` pairs each.
"""

from __future__ import annotations

import lightning as L
import torch
from torch import Tensor, nn

from uavfuse.data.stream import normalise_images
from uavfuse.errors import ConfigError
from uavfuse.evidential import edl_loss
from uavfuse.stages.common import StepSchedule, build_optimizer, warmup_steps
from uavfuse.stages.configs import TrackerStageConfig
from uavfuse.tracker.loss import (
    BACKGROUND,
    UAV,
    evidential_loss,
    gaussian_loss,
    siamcar_loss,
    tracker_targets,
)
from uavfuse.tracker.model import SiamTracker, backbone_parts
from uavfuse.tracker.verify import VerificationHead, box_crops, drifted_boxes, reference_crop


def trainable(tracker: SiamTracker, cfg: TrackerStageConfig) -> tuple[list[nn.Module], list[nn.Module]]:
    """The modules the phase trains (module docs): from the start, and from ``backbone_from_epoch`` on."""
    if cfg.phase == "siamcar":
        neck, layers = backbone_parts(tracker)
        heads = [tracker.cls_tower, tracker.box_tower, tracker.cls, tracker.cen, tracker.ltrb, *neck]
        return heads, layers if cfg.train_backbone else []
    head = {"gaussian": tracker.var, "evidential": tracker.evi, "verify": tracker.verifier}[cfg.phase]
    if head is None:
        raise ConfigError(f"the {cfg.phase} phase needs a tracker with the {cfg.phase} head")
    return [head], []


class TrackerStage(L.LightningModule):
    """Trains ``tracker`` in one phase; batches are ``(template, search, box)`` of :class:`TrackingPairs`."""

    def __init__(self, tracker: SiamTracker, cfg: TrackerStageConfig) -> None:
        super().__init__()
        self.tracker, self.cfg = tracker, cfg
        self.heads, self.backbone_layers = trainable(tracker, cfg)
        self.backbone_step = cfg.backbone_from_epoch * cfg.steps_per_epoch
        warm = warmup_steps(cfg.optim, cfg.steps_per_epoch, cfg.total_steps)
        self.schedule = StepSchedule(cfg.optim, cfg.total_steps, warm, cfg.steps_per_epoch)
        tracker.requires_grad_(False)
        for module in self.heads:
            module.requires_grad_(True)

    def _set_modes(self) -> None:
        self.tracker.eval()  # frozen parts: batch norm statistics stay as trained
        training = self.heads + (self.backbone_layers if self.global_step >= self.backbone_step else [])
        for module in training:
            module.requires_grad_(True)
            module.train()

    def on_train_epoch_start(self) -> None:
        self._set_modes()

    def on_train_batch_start(self, batch, batch_idx: int) -> None:
        if self.backbone_layers and self.global_step == self.backbone_step:
            self._set_modes()  # the backbone starts training at this step
        self.schedule.apply(self.trainer.optimizers[0], self.global_step)

    def kl_weight(self) -> float:
        span = self.cfg.kl_anneal_fraction * self.cfg.total_steps
        return 1.0 if span == 0 else min(1.0, self.global_step / span)

    def training_step(self, batch: tuple[Tensor, Tensor, Tensor], batch_idx: int) -> Tensor:
        loss = self.phase_loss(*batch)
        self.log("train/loss", loss, on_step=True, prog_bar=True, batch_size=len(batch[2]))
        return loss

    def phase_loss(self, template: Tensor, search: Tensor, box: Tensor) -> Tensor:
        """This phase's loss (module docs) on uint8 ``template``, ``search`` crops and the ``box`` [B, 4]."""
        template, search = normalise_images(template), normalise_images(search)
        if self.cfg.phase == "verify":
            return self.verification_loss(template, search, box)
        out = self.tracker(template, search)
        targets = tracker_targets(box, self.tracker.geometry)
        if self.cfg.phase == "gaussian":
            return gaussian_loss(out, targets)
        if self.cfg.phase == "evidential":
            return evidential_loss(out, targets, kl_weight=self.kl_weight())
        parts = siamcar_loss(out, targets)
        for name in ("cls", "cen", "loc"):
            self.log(f"train/{name}", parts[name], on_step=True, batch_size=len(box))
        return parts["total"]

    def verification_loss(self, template: Tensor, search: Tensor, box: Tensor) -> Tensor:
        """EDL loss of the verification head on each pair's true box (uav) and a drifted box (background)."""
        backbone, verifier, side = self.tracker.backbone, self.tracker.verifier, self.tracker.geometry.verify
        generator = torch.Generator(device=box.device).manual_seed(int(self.global_step))
        crops = torch.cat(
            [box_crops(search, box, side), box_crops(search, drifted_boxes(box, generator), side)]
        )
        reference = VerificationHead.embed(backbone, reference_crop(template, side))
        evidence = verifier(reference.repeat(2, 1), VerificationHead.embed(backbone, crops))
        labels = torch.cat([torch.full_like(box[:, 0], UAV), torch.full_like(box[:, 0], BACKGROUND)]).long()
        return edl_loss(evidence.float(), labels, kl_weight=self.kl_weight())

    def configure_optimizers(self) -> torch.optim.Optimizer:
        """``optim``'s optimiser over the phase's modules and, when they train, the backbone layers (frozen
        until ``backbone_step``: no gradient, so the optimiser skips them), each group at its ``base_lr``."""
        lr0, weight_decay = self.cfg.optim.lr0, self.cfg.optim.weight_decay
        parts = [(self.heads, lr0)]
        if self.backbone_layers:
            parts.append((self.backbone_layers, lr0 * self.cfg.backbone_lr_scale))
        groups = [
            {
                "params": [p for m in modules for p in m.parameters()],
                "lr": lr,
                "base_lr": lr,
                "weight_decay": weight_decay,
            }
            for modules, lr in parts
        ]
        return build_optimizer(groups, self.cfg.optim)
