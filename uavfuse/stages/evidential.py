"""Evidential stage (the study's Stage 2): only the Dirichlet evidence head trains on the frozen
Stage-1 network (every other parameter frozen, batch norm in eval mode, so the detector's boxes,
objectness and variances are exactly those of the Gaussian stage).

Loss: λ_evi · EDL (:class:`~uavfuse.detector.loss.DetectionLoss` component ``evi``: positives as uav,
sampled and class-balanced background anchors) with ``kl_weight = min(1, epoch / kl_anneal_epochs)``
(DESIGN.md §3). ``epoch`` is fractional, ``global_step / steps_per_epoch``, so the annealing is smooth
and also defined for budgets given in steps (a stage shorter than ``kl_anneal_epochs`` epochs never
reaches weight 1 — size ``kl_anneal_epochs`` to the budget in short presets). Optimiser: AdamW,
lr0 1e-3, cosine-annealed (to ``lrf``) over the stage's budget.
"""

from __future__ import annotations

from typing import Any, ClassVar

from torch import Tensor

from uavfuse.errors import ConfigError
from uavfuse.evidential import kl_annealing_weight
from uavfuse.stages.baseline import BaselineStage
from uavfuse.stages.common import param_groups
from uavfuse.stages.configs import EvidentialConfig


class EvidentialStage(BaselineStage):
    """Trains the evidence head of a YOLOv5 with ``gaussian=True, evidential=True`` (see module docs)."""

    stage: ClassVar[str] = "evidential"
    cfg: EvidentialConfig

    def set_phase(self, step: int) -> None:
        if self.model.detect.evi is None:
            raise ConfigError("the evidential stage needs a model built with evidential=True")
        self.model.set_trainable("evidence")

    def optimizer_groups(self) -> list[dict[str, Any]]:
        return param_groups(self.model, self.cfg.optim.weight_decay, self.cfg.optim.lr0)

    def kl_weight(self, step: int) -> float:
        """``min(1, (step / steps_per_epoch) / kl_anneal_epochs)``."""
        return kl_annealing_weight(step / self.steps_per_epoch, self.cfg.kl_anneal_epochs)

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        if self.logs_this_step():
            self.log("train/kl_weight", self.kl_weight(self.global_step), batch_size=batch["images"].shape[0])
        return super().training_step(batch, batch_idx)
