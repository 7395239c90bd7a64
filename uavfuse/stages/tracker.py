"""Tracker stages (the study's appendix): SiamCAR training, then the Gaussian head, then the evidential head.

One LightningModule, three phases (``TrackerStageConfig.phase``), each trained on template/search pairs
(:class:`uavfuse.tracker.pairs.TrackingPairs`, uint8 batches normalised here as the detector's input):

- ``siamcar``: the towers and the cls / centerness / box convs train on the SiamCAR loss
  (:func:`uavfuse.tracker.loss.siamcar_loss`, λ₁ = 1, λ₂ = 3); the backbone (the stream's trained detector
  layers) trains too only with ``train_backbone``;
- ``gaussian``: only the variance head trains, on λ_var · NLL (:func:`uavfuse.tracker.loss.gaussian_loss`);
- ``evidential``: only the evidence head trains, on the balanced EDL loss
  (:func:`uavfuse.tracker.loss.evidential_loss`) with the KL weight annealed linearly from 0 to 1 over the
  first ``kl_anneal_fraction`` of the steps (the appendix: over the first 10 of 40 epochs);
- ``verify``: only the verification head trains (:mod:`uavfuse.tracker.verify`), on the EDL loss of one
  positive (the true box's crop in the search image) and one negative (a drifted box's) per pair, the
  template's crop being the template image itself (it is the box's context crop), KL annealed as above.

Frozen parts keep batch norm in eval mode. Optimiser: SGD (momentum 0.9, weight decay 1e-4 as the
appendix) or Adam (``optimizer: adam``; the small verification head trains reliably with it, SGD's
ReLU evidence often dies), the learning rate cosine-annealed to 1 % over ``max_steps`` (torch's
``CosineAnnealingLR``).
"""

from __future__ import annotations

from dataclasses import dataclass

import lightning as L
import torch
from torch import Tensor, nn

from uavfuse.data.stream import normalise_images
from uavfuse.errors import ConfigError
from uavfuse.evidential import edl_loss
from uavfuse.tracker.loss import (
    BACKGROUND,
    UAV,
    evidential_loss,
    gaussian_loss,
    siamcar_loss,
    tracker_targets,
)
from uavfuse.tracker.model import SiamTracker
from uavfuse.tracker.verify import VERIFY, VerificationHead, box_crops, drifted_boxes

PHASES = ("siamcar", "gaussian", "evidential", "verify")
OPTIMIZERS = ("sgd", "adam")


@dataclass
class TrackerStageConfig:
    """One tracker stage (module docs); ``lr`` is SGD's initial learning rate."""

    phase: str = "siamcar"
    optimizer: str = "sgd"
    max_steps: int = 300
    batch_size: int = 32
    lr: float = 1e-2
    momentum: float = 0.9
    weight_decay: float = 1e-4
    train_backbone: bool = False
    kl_anneal_fraction: float = 0.25

    def __post_init__(self) -> None:
        if self.phase not in PHASES:
            raise ConfigError(f"tracker stage phase must be one of {PHASES}, got {self.phase!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ConfigError(f"tracker stage optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.max_steps < 1 or self.batch_size < 1 or self.lr <= 0 or not 0 <= self.kl_anneal_fraction <= 1:
            raise ConfigError(
                f"tracker stage: max_steps, batch_size >= 1, lr > 0, kl_anneal_fraction in [0, 1]; got {self}"
            )


def trainable(tracker: SiamTracker, cfg: TrackerStageConfig) -> list[nn.Module]:
    """The modules the phase trains (module docs)."""
    if cfg.phase == "siamcar":
        heads = [tracker.cls_tower, tracker.box_tower, tracker.cls, tracker.cen, tracker.ltrb]
        return [tracker.backbone, *heads] if cfg.train_backbone else heads
    head = {"gaussian": tracker.var, "evidential": tracker.evi, "verify": tracker.verifier}[cfg.phase]
    if head is None:
        raise ConfigError(f"the {cfg.phase} phase needs a tracker with the {cfg.phase} head")
    return [head]


class TrackerStage(L.LightningModule):
    """Trains ``tracker`` in one phase; batches are ``(template, search, box)`` of :class:`TrackingPairs`."""

    def __init__(self, tracker: SiamTracker, cfg: TrackerStageConfig) -> None:
        super().__init__()
        self.tracker, self.cfg = tracker, cfg
        self.modules_trained = trainable(tracker, cfg)
        tracker.requires_grad_(False)
        for module in self.modules_trained:
            module.requires_grad_(True)

    def on_train_epoch_start(self) -> None:
        self.tracker.eval()  # frozen parts: batch norm statistics stay as trained
        for module in self.modules_trained:
            module.train()

    def kl_weight(self) -> float:
        span = self.cfg.kl_anneal_fraction * self.cfg.max_steps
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
        targets = tracker_targets(box)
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
        backbone, verifier = self.tracker.backbone, self.tracker.verifier
        generator = torch.Generator(device=box.device).manual_seed(int(self.global_step))
        crops = torch.cat([box_crops(search, box), box_crops(search, drifted_boxes(box, generator))])
        reference = VerificationHead.embed(
            backbone, nn.functional.interpolate(template, size=VERIFY, mode="bilinear")
        )
        evidence = verifier(reference.repeat(2, 1), VerificationHead.embed(backbone, crops))
        labels = torch.cat([torch.full_like(box[:, 0], UAV), torch.full_like(box[:, 0], BACKGROUND)]).long()
        return edl_loss(evidence.float(), labels, kl_weight=self.kl_weight())

    def configure_optimizers(self):
        params = [p for module in self.modules_trained for p in module.parameters()]
        cfg = self.cfg
        if cfg.optimizer == "sgd":
            optimizer = torch.optim.SGD(
                params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay
            )
        else:
            optimizer = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        schedule = torch.optim.lr_scheduler.CosineAnnealingLR(
            optimizer, T_max=cfg.max_steps, eta_min=cfg.lr * 0.01
        )
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}
