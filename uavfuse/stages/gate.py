"""Gate stage: train the ``gated`` fusion's GateMLP on both streams' frame-level train-split beliefs.

Data: batches ``(b_rgb [B, 2], b_ir [B, 2], presence [B])`` of float32 tensors — the visible and
infrared beliefs ``[b_uav, b_bg]`` of the paired train-split frames under one opinion encoding (a gate
is trained per encoding and applied under it only) and frame-level presence = present in either
modality (DESIGN.md §3); the study builds them with ``uavfuse.fusion.methods.gate_inputs``.

Loss: ``BCE(P_fused(uav), presence)`` with the gated opinion ``b = g b_rgb + (1 - g) b_ir``,
``u = 1 - sum b`` and ``P_fused(uav) = b_uav + u / 2`` (uniform base rate). A frame where both
streams are vacuous has ``P = 1/2`` whatever ``g`` is: it adds a constant to the loss and no gradient.
Optimiser (the study gives only "20 epochs, frozen backbones"; our choice): Adam, lr 1e-2, constant,
mini-batches of 256 frames reshuffled every epoch — about 100 parameters need no schedule, and
mini-batches give a few hundred steps on the synthetic splits instead of 20 full-batch steps.
"""

from __future__ import annotations

import lightning as L
import torch
from torch import Tensor
from torch.nn import functional as F
from torch.utils.data import DataLoader, TensorDataset

from uavfuse.evidential import GateMLP, gated_fusion
from uavfuse.stages.configs import GateConfig

RGB, IR = "visible", "infrared"


def fused_uav_probability(gate: GateMLP, b_rgb: Tensor, b_ir: Tensor) -> Tensor:
    """``P_fused(uav) = b_uav + u / 2`` of the gated opinion, [N]."""
    return gated_fusion(gate(b_rgb, b_ir), b_rgb, b_ir).projected()[..., 0]


def gate_bce(gate: GateMLP, b_rgb: Tensor, b_ir: Tensor, present: Tensor) -> Tensor:
    """Mean BCE between P_fused(uav) and presence (torch clamps log at -100, so saturated P is finite)."""
    return F.binary_cross_entropy(fused_uav_probability(gate, b_rgb, b_ir), present)


class GateStage(L.LightningModule):
    """LightningModule training a :class:`GateMLP`; batches are ``(b_rgb, b_ir, presence)``."""

    def __init__(self, cfg: GateConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.gate = GateMLP(num_classes=2, hidden=cfg.hidden)

    def training_step(self, batch: tuple[Tensor, Tensor, Tensor], batch_idx: int) -> Tensor:
        b_rgb, b_ir, present = batch
        loss = gate_bce(self.gate, b_rgb, b_ir, present)
        self.log(
            "train/bce",
            loss,
            on_step=False,
            on_epoch=True,
            prog_bar=True,
            batch_size=len(present),
            sync_dist=True,
        )
        return loss

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.gate.parameters(), lr=self.cfg.lr)


def gate_loader(dataset: TensorDataset, cfg: GateConfig, seed: int) -> DataLoader:
    """Shuffled mini-batches with a generator seeded by ``seed`` (reproducible order)."""
    generator = torch.Generator().manual_seed(seed)
    return DataLoader(dataset, batch_size=cfg.batch_size, shuffle=True, generator=generator)
