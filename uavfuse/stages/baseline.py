"""Baseline stage: standard YOLOv5 training; also the base class of the Gaussian and evidential stages.

Recipe (DESIGN.md §3, §8): SGD (Nesterov, momentum 0.937), lr0 0.01, weight decay 5e-4 on conv /
linear weights only, warm-up then linear decay to ``lr0 * lrf`` over the stage's step budget
(:class:`~uavfuse.stages.common.StepSchedule`), gradient-norm clipping at 10 (YOLOv5 v7.0), and a
:class:`~uavfuse.stages.common.ModelEMA` whose weights are what is validated and saved. Loss: box,
objectness and class terms of :class:`~uavfuse.detector.loss.DetectionLoss` (λ_box 0.05, λ_obj 1.0,
λ_cls 0.5 before the reference's per-level scaling). Weight decay is not rescaled by the batch size
(the reference's ``nbs = 64`` rule): the configured value is what the optimiser uses.

Batches: training ``{"images": float32 [B, 3, H, W], "targets": float32 [M, 6]}`` with targets
``(image, class, cx, cy, w, h)`` in input pixels; validation ``{"images", "meta"}`` as
:mod:`uavfuse.data.stream` documents (letterboxed full frames, ground truth in original pixels).

Validation (every epoch, or every ``val_every_steps``): the EMA model's selected detection per frame
(the maximum-confidence survivor above ``conf_thres``, :func:`~uavfuse.detector.postprocess.select_detection`)
mapped back to original pixels, scored by its confidence; ``val/ap50`` = AP@0.5 over the val frames
(:func:`uavfuse.metrics.average_precision`, at most one box per frame).

Memory format: model, EMA and images are channels-last (NHWC), which oneDNN and cuDNN convolve
faster (about 1.2× per training step on a 2-core CPU); saved weights load into any layout.

Counters: every schedule is a function of ``global_step`` (optimizer steps), so a run resumed from a
Lightning checkpoint continues exactly; the EMA state (weights and update count) travels in the
checkpoint under ``"ema"``.

Per-step cost (``benchmarks/bench_train_step.py`` times a fit against a bare loop of the same step):
``requires_grad`` is set only when :meth:`BaselineStage.phase_of` changes (setting it for every
parameter cost ~3 ms a step), and the training scalars reach ``self.log`` only on the steps Lightning
writes to its logger (``trainer.log_every_n_steps``; each call is ~0.5 ms of Lightning bookkeeping).
"""

from __future__ import annotations

from typing import Any, ClassVar

import lightning as L
import numpy as np
import torch
from torch import Tensor

from uavfuse.detector.loss import STAGE_COMPONENTS, DetectionLoss
from uavfuse.detector.model import YOLOv5
from uavfuse.detector.postprocess import detect_frames
from uavfuse.metrics.detection import average_precision
from uavfuse.stages.common import (
    ModelEMA,
    StepSchedule,
    build_optimizer,
    param_groups,
    resolve_steps,
    set_frozen_norm_eval,
    warmup_steps,
)
from uavfuse.stages.configs import DetectorStageConfig


class BaselineStage(L.LightningModule):
    """Trains ``model`` (a :class:`~uavfuse.detector.model.YOLOv5`) under ``cfg``; see the module docs.

    ``steps_per_epoch``: optimizer steps in one pass over the training loader (fixes budgets given in
    epochs, warm-up epochs and fractional epochs); ``conf_thres``: post-processing threshold of the
    validation selection.
    """

    stage: ClassVar[str] = "baseline"
    ddp_finds_unused: ClassVar[bool] = False
    """Whether DDP must detect parameters left without a gradient in some steps (the Gaussian stage:
    plain DDP stops at its first step, measured on the smoke study; the others train under plain DDP)."""

    def __init__(
        self,
        model: YOLOv5,
        cfg: DetectorStageConfig,
        *,
        steps_per_epoch: int,
        conf_thres: float = 0.25,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.model = model
        self.cfg = cfg
        self.seed = int(seed)
        self.steps_per_epoch = int(steps_per_epoch)
        self.conf_thres = float(conf_thres)
        self.total_steps = self._budget()
        self.schedule = self.build_schedule()
        self.loss_fn = DetectionLoss.from_model(
            model, components=STAGE_COMPONENTS[self.stage], config=cfg.loss
        )
        self.set_phase(0)
        self._phase: int | None = None  # the phase set_phase last applied in training (None: not yet)
        self.ema = ModelEMA(model, cfg.ema_decay, cfg.ema_tau)
        self.last_val_ap50: float | None = None
        self.last_val_step: int | None = None
        self._val_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    # --- stage-specific hooks (overridden by the Gaussian and evidential stages) ----------------------
    @classmethod
    def phase_steps(cls, cfg: DetectorStageConfig, steps_per_epoch: int) -> dict[str, int]:
        """Optimizer steps of each training phase of the stage under ``cfg``, in training order (their
        sum is the stage's budget; baseline and evidential: one phase, ``train``)."""
        return {"train": resolve_steps(cfg.epochs, cfg.max_steps, steps_per_epoch, cls.stage)}

    def _budget(self) -> int:
        return sum(self.phase_steps(self.cfg, self.steps_per_epoch).values())

    def phase_of(self, step: int) -> int:
        """The training phase of optimizer step ``step`` (baseline: one); :meth:`set_phase` gives every
        step of a phase the same ``requires_grad``."""
        return 0

    def set_phase(self, step: int) -> None:
        """Set ``requires_grad`` for optimizer step ``step`` (baseline: everything trains)."""
        self.model.set_trainable(*self.model.parameter_groups())

    def optimizer_groups(self) -> list[dict[str, Any]]:
        return param_groups(self.model, self.cfg.optim.weight_decay, self.cfg.optim.lr0, trainable_only=False)

    def build_schedule(self) -> StepSchedule:
        """LR / momentum schedule over the whole budget (raises ConfigError if the warm-up does not fit)."""
        warm = warmup_steps(self.cfg.optim, self.steps_per_epoch, self.total_steps)
        return StepSchedule(self.cfg.optim, self.total_steps, warm, self.steps_per_epoch)

    def apply_schedule(self, optimizer: torch.optim.Optimizer, step: int) -> None:
        self.schedule.apply(optimizer, step)

    def kl_weight(self, step: int) -> float | None:
        return None

    # --- Lightning ----------------------------------------------------------------------------------
    def configure_optimizers(self) -> torch.optim.Optimizer:
        return build_optimizer(self.optimizer_groups(), self.cfg.optim)

    def train(self, mode: bool = True) -> BaselineStage:
        """Lightning's train/eval switch; frozen normalisation layers stay in eval mode while training."""
        super().train(mode)
        if mode:
            set_frozen_norm_eval(self.model)
        return self

    def setup(self, stage: str) -> None:
        """Channels-last before the strategy moves (and, under DDP, wraps) the model, so DDP's gradient
        buckets take the parameters' final strides."""
        self.model.to(memory_format=torch.channels_last)

    def on_fit_start(self) -> None:
        self.ema.module.to(self.device, memory_format=torch.channels_last)

    def on_train_start(self) -> None:
        self.train(True)  # Lightning 2.x leaves the module's mode as it finds it

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        step = self.global_step
        phase = self.phase_of(step)
        if phase != self._phase:  # the first step of a fit (fresh or resumed) or of a new phase
            self.set_phase(step)
            self.train(True)  # refresh which normalisation layers are frozen
            self._phase = phase
        self.apply_schedule(self.trainer.optimizers[0], step)

    def logs_this_step(self) -> bool:
        """Whether Lightning writes this optimizer step's metrics to its logger: its rule for
        ``log_every_n_steps`` (step ``global_step + 1`` a multiple of it, or the trainer stopping)."""
        every = self.trainer.log_every_n_steps
        return every > 0 and ((self.global_step + 1) % every == 0 or self.trainer.should_stop)

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        out = self.model(batch["images"].contiguous(memory_format=torch.channels_last))
        # the loss's random background anchors are drawn from (seed, step), not from the global RNG,
        # so a stage resumed from a checkpoint draws what an uninterrupted one draws
        self.loss_fn.generator = torch.Generator(batch["images"].device).manual_seed(
            self.seed * 1_000_003 + self.global_step * 7919 + batch_idx
        )
        total, parts = self.loss_fn(out, batch["targets"], kl_weight=self.kl_weight(self.global_step))
        if self.logs_this_step():
            size = batch["images"].shape[0]
            self.log("train/loss", total.detach(), prog_bar=True, batch_size=size)
            for name in self.loss_fn.components:
                self.log(f"train/{name}", parts[name], batch_size=size)
        return total

    def optimizer_step(self, *args: Any, **kwargs: Any) -> None:
        """The optimizer step, then the EMA update (before any callback sees the step, so a checkpoint
        written at this step holds the matching EMA state)."""
        super().optimizer_step(*args, **kwargs)
        self.ema.update(self.model)

    def on_validation_epoch_start(self) -> None:
        self.ema.module.to(self.device)
        self._val_rows = []

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        frames, box = detect_frames(self.ema.module, batch["images"], batch["meta"], self.conf_thres)
        score = frames.confidence.detach().double().cpu().numpy()
        self._val_rows.append((box, score, np.asarray(batch["meta"]["gt_box"], dtype=np.float64)))

    def on_validation_epoch_end(self) -> None:
        if not self._val_rows:
            return
        box, score, gt = (np.concatenate(parts) for parts in zip(*self._val_rows, strict=True))
        ap = average_precision(box, score, gt, iou_threshold=0.5)
        self.last_val_ap50 = float(ap)
        self.last_val_step = int(self.global_step)
        self.log("val/ap50", float(ap), prog_bar=True, sync_dist=True)  # DDP: mean of the ranks' shards
        self._val_rows = []

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["ema"] = self.ema.state_dict()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self.ema.load_state_dict(checkpoint["ema"])
