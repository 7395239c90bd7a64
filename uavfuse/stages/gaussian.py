"""Gaussian stage (the study's Stage 1): box log-variance heads on the baseline, then full fine-tuning.

Two phases inside one step budget (DESIGN.md §3):
1. head warm-up, the first ``head_steps`` optimizer steps (``head_max_steps``, else ``head_epochs`` ×
   steps per epoch; 0 skips it): only the ``var`` head trains (everything else frozen, batch norm in
   eval mode) at the constant ``head_lr`` (1e-3);
2. full fine-tune, the remaining ``max_steps`` / ``epochs`` budget: every parameter trains with the
   stage's optimiser (AdamW, lr0 1e-4, weight decay 1e-4 on weights only), cosine-annealed to
   ``lr0 * lrf`` (1 %) over this phase, after an optional warm-up (``optim.warmup_*``, counted from the
   start of the phase).
Loss in both phases: box + objectness + class + λ_var · Gaussian NLL (λ_var 0.1). One AdamW holds all
parameters from the start; frozen ones get no gradient and so no update, moment or weight decay.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch

from uavfuse.errors import ConfigError
from uavfuse.stages.baseline import BaselineStage
from uavfuse.stages.common import (
    StepSchedule,
    param_groups,
    resolve_steps,
    warmup_steps,
)
from uavfuse.stages.configs import GaussianConfig


class GaussianStage(BaselineStage):
    """Trains a YOLOv5 with ``gaussian=True`` initialised from the baseline (see module docs)."""

    stage: ClassVar[str] = "gaussian"
    ddp_finds_unused: ClassVar[bool] = True
    cfg: GaussianConfig

    @classmethod
    def phase_steps(cls, cfg: GaussianConfig, steps_per_epoch: int) -> dict[str, int]:
        """``head`` (the warm-up; 0 when skipped) and ``fine-tune`` steps (module docs)."""
        if cfg.head_max_steps == 0 or (cfg.head_max_steps is None and not cfg.head_epochs):
            head = 0
        else:
            head = resolve_steps(cfg.head_epochs, cfg.head_max_steps, steps_per_epoch, "gaussian head")
        return {
            "head": head,
            "fine-tune": resolve_steps(cfg.epochs, cfg.max_steps, steps_per_epoch, cls.stage),
        }

    def _budget(self) -> int:
        if self.model.detect.var is None:
            raise ConfigError("the gaussian stage needs a model built with gaussian=True")
        phases = self.phase_steps(self.cfg, self.steps_per_epoch)
        self.head_steps, self.finetune_steps = phases["head"], phases["fine-tune"]
        return self.head_steps + self.finetune_steps

    def in_head_phase(self, step: int) -> bool:
        return step < self.head_steps

    def phase_of(self, step: int) -> int:
        """0 in the head warm-up, 1 in the full fine-tune."""
        return 0 if self.in_head_phase(step) else 1

    def set_phase(self, step: int) -> None:
        if self.in_head_phase(step):
            self.model.set_trainable("var")
        else:
            self.model.set_trainable(*self.model.parameter_groups())

    def optimizer_groups(self) -> list[dict[str, Any]]:
        wd, lr0 = self.cfg.optim.weight_decay, self.cfg.optim.lr0
        var_ids = {id(p) for p in self.model.group_parameters("var")}
        var_names = {name for name, p in self.model.named_parameters() if id(p) in var_ids}
        head = param_groups(
            self.model, wd, self.cfg.head_lr, var_names.__contains__, tag="var_", trainable_only=False
        )
        body = param_groups(
            self.model, wd, lr0, lambda name: name not in var_names, tag="body_", trainable_only=False
        )
        return head + body

    def build_schedule(self) -> StepSchedule:
        """The fine-tune phase's schedule (its step 0 is the first fine-tune step)."""
        warm = warmup_steps(self.cfg.optim, self.steps_per_epoch, self.finetune_steps)
        return StepSchedule(self.cfg.optim, self.finetune_steps, warm, self.steps_per_epoch)

    def apply_schedule(self, optimizer: torch.optim.Optimizer, step: int) -> None:
        if self.in_head_phase(step):
            for group in optimizer.param_groups:
                group["lr"] = self.cfg.head_lr if group["name"].startswith("var_") else 0.0
            return
        self.schedule.apply(optimizer, step - self.head_steps, base_lr=self.cfg.optim.lr0)
