"""Lightning callback printing a training stage's plain progress lines (:mod:`uavfuse.console`).

Contract: on global rank 0, one line when training starts (the stage's budget in optimizer steps, or
the step it resumes at), a few progress lines with steps/s and ETA, and one final line when ``fit`` ends
(after Lightning's bar, if any, has closed). The budget is Lightning's ``estimated_stepping_batches``
(``max_steps`` of a step-budgeted stage, epochs × batches ÷ accumulation of the epoch-budgeted gate); the
count is ``trainer.global_step``. It prints nothing else and leaves Lightning's own bar alone.
"""

from __future__ import annotations

from typing import Any

import lightning as L
from lightning.pytorch.callbacks import Callback

from uavfuse.console import ProgressLine


class StageProgress(Callback):
    """Progress lines of stage ``stage`` on ``label`` (e.g. ``infrared seed 0``); ``line_options`` go to
    :class:`~uavfuse.console.ProgressLine` (``every``, ``min_seconds``, ``clock``)."""

    def __init__(self, label: str, stage: str, **line_options: Any) -> None:
        self.label = label
        self.stage = stage
        self.line_options = line_options
        self._line: ProgressLine | None = None

    def on_train_start(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        budget = int(trainer.estimated_stepping_batches)
        self._line = ProgressLine(self.label, self.stage, budget, "steps", **self.line_options)
        self._line.start(trainer.global_step)

    def on_train_batch_end(
        self, trainer: L.Trainer, module: L.LightningModule, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        if self._line is not None:
            self._line.update(trainer.global_step)

    def on_fit_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if self._line is not None:
            self._line.finish(trainer.global_step)
            self._line = None
