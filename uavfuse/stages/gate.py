"""Gate stage: train the ``gated`` fusion's GateMLP on both streams' frame-level train-split beliefs.

Data: the two streams' train-split records (:mod:`uavfuse.records.schema` frames) joined on
``(sequence, frame)`` (inner join: a frame enters only when both streams have it). Inputs are the
beliefs ``[b_uav, b_bg]`` of the visible (RGB) and the infrared stream under one opinion encoding
(``uavfuse.evidential.encode_opinion``; a gate is trained per encoding and applied under it only);
the target is frame-level presence = present in either modality (DESIGN.md §3).

Loss: ``BCE(P_fused(uav), presence)`` with the gated opinion ``b = g b_rgb + (1 - g) b_ir``,
``u = 1 - sum b`` and ``P_fused(uav) = b_uav + u / 2`` (uniform base rate). A frame where both
streams are vacuous has ``P = 1/2`` whatever ``g`` is: it adds a constant to the loss and no gradient.
Optimiser (the study gives only "20 epochs, frozen backbones"; our choice): Adam, lr 1e-2, constant,
mini-batches of 256 frames reshuffled every epoch — about 100 parameters need no schedule, and
mini-batches give a few hundred steps on the synthetic splits instead of 20 full-batch steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import lightning as L
import numpy as np
import pandas as pd
import torch
from torch import Tensor
from torch.nn import functional as F
from torch.utils.data import DataLoader, TensorDataset

from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evidential import ENCODINGS, GateMLP, Opinion, encode_opinion, gated_fusion

RGB, IR = "visible", "infrared"


@dataclass
class GateConfig:
    """Gate-stage settings (see module docs)."""

    epochs: int = 20
    lr: float = 1e-2
    batch_size: int = 256
    hidden: int = 16
    record_stride: int = 1  # the train-split records (what the gate learns from) keep every n-th frame

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.lr <= 0 or min(self.batch_size, self.hidden, self.record_stride) < 1:
            raise ConfigError(
                f"gate config needs epochs, batch_size, hidden, record_stride >= 1 and lr > 0, got {self}"
            )


def _encoded(records: pd.DataFrame, encoding: str) -> pd.DataFrame:
    """``records`` with ``b_uav, b_bg`` replaced by the beliefs under ``encoding`` (as recorded under
    ``vacuous``; ``objectness`` reads ``u``, ``detected`` and ``objectness`` too)."""
    if encoding not in ENCODINGS:
        raise ConfigError(
            f"gate training: unknown opinion encoding {encoding!r}; expected one of {ENCODINGS}"
        )
    if encoding == "vacuous":
        return records
    opinion = Opinion(
        torch.tensor(records[["b_uav", "b_bg"]].to_numpy(np.float64)),
        torch.tensor(records["u"].to_numpy(np.float64)),
    )
    detected = torch.tensor(records["detected"].to_numpy(bool))
    objectness = torch.tensor(records["objectness"].to_numpy(np.float64))
    belief = encode_opinion(opinion, objectness, detected, encoding).belief.numpy()
    return records.assign(b_uav=belief[:, 0], b_bg=belief[:, 1])


def gate_training_table(rgb: pd.DataFrame, ir: pd.DataFrame, encoding: str = "vacuous") -> pd.DataFrame:
    """Inner join of the two streams' records on (sequence, frame): columns ``b_uav_rgb, b_bg_rgb,
    b_uav_ir, b_bg_ir`` (float64, under ``encoding``) and ``present`` (bool, present in either
    modality)."""
    keys = ["sequence", "frame"]
    cols = [*keys, "b_uav", "b_bg", "gt_exist"]
    rgb, ir = _encoded(rgb, encoding), _encoded(ir, encoding)
    table = rgb[cols].merge(ir[cols], on=keys, how="inner", suffixes=("_rgb", "_ir"))
    if table.empty:
        raise DatasetError("gate training: the visible and infrared records share no (sequence, frame)")
    table["present"] = table["gt_exist_rgb"] | table["gt_exist_ir"]
    return table[[*keys, "b_uav_rgb", "b_bg_rgb", "b_uav_ir", "b_bg_ir", "present"]]


def gate_tensors(table: pd.DataFrame) -> TensorDataset:
    """``(b_rgb [N, 2], b_ir [N, 2], presence [N])`` float32 tensors from :func:`gate_training_table`."""
    b_rgb = torch.tensor(table[["b_uav_rgb", "b_bg_rgb"]].to_numpy(np.float32))
    b_ir = torch.tensor(table[["b_uav_ir", "b_bg_ir"]].to_numpy(np.float32))
    present = torch.tensor(table["present"].to_numpy(np.float32))
    return TensorDataset(b_rgb, b_ir, present)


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
        self.log("train/bce", loss, on_step=False, on_epoch=True, prog_bar=True, batch_size=len(present))
        return loss

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.gate.parameters(), lr=self.cfg.lr)


def gate_loader(dataset: TensorDataset, cfg: GateConfig, seed: int) -> DataLoader:
    """Shuffled mini-batches with a generator seeded by ``seed`` (reproducible order)."""
    generator = torch.Generator().manual_seed(seed)
    return DataLoader(dataset, batch_size=cfg.batch_size, shuffle=True, generator=generator)
