"""The training stages' settings (Hydra structured configs of ``train.*`` and ``detect_track.*``).

Apart from the LightningModules that read them (:mod:`uavfuse.stages.baseline`, ``gaussian``,
``evidential``, ``gate``, ``tracker``, whose module docs give each recipe) so that a study's config
composes, and ``uavfuse detect`` starts, without importing the training framework.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from uavfuse.detector.loss import LossConfig
from uavfuse.errors import ConfigError
from uavfuse.stages.common import OptimConfig, adamw_cosine


@dataclass
class DetectorStageConfig:
    """Budget, batch, optimiser, EMA and loss of one detector stage.

    The budget is ``max_steps`` optimizer steps when set, else ``epochs`` × steps per epoch (an epoch is
    one pass over the training index; with ``accumulate`` batches per step). ``val_every_steps`` None
    validates at the end of every epoch, else every that many optimizer steps; ``validate`` False
    skips validation altogether (short CPU schedules, where the study's records evaluate the streams).
    """

    epochs: float | None = 20.0
    max_steps: int | None = None
    batch_size: int = 16
    accumulate: int = 1
    grad_clip: float | None = 10.0
    optim: OptimConfig = field(default_factory=OptimConfig)
    ema_decay: float = 0.9999
    ema_tau: float = 2000.0
    loss: LossConfig = field(default_factory=LossConfig)
    val_every_steps: int | None = None
    validate: bool = True

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.accumulate < 1:
            raise ConfigError(
                f"batch_size and accumulate must be >= 1, got {self.batch_size}, {self.accumulate}"
            )
        if self.epochs is None and self.max_steps is None:
            raise ConfigError("a stage needs a budget: epochs or max_steps")


@dataclass
class GaussianConfig(DetectorStageConfig):
    """Detector-stage settings plus the head warm-up phase; ``epochs`` / ``max_steps`` is the fine-tune."""

    epochs: float | None = 25.0
    batch_size: int = 64
    optim: OptimConfig = field(default_factory=lambda: adamw_cosine(1e-4))
    head_epochs: float | None = 5.0
    head_max_steps: int | None = None
    head_lr: float = 1e-3

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.head_lr <= 0:
            raise ConfigError(f"head_lr must be > 0, got {self.head_lr}")


@dataclass
class EvidentialConfig(DetectorStageConfig):
    """Detector-stage settings plus the KL annealing length in (fractional) epochs."""

    epochs: float | None = 20.0
    batch_size: int = 64
    optim: OptimConfig = field(default_factory=lambda: adamw_cosine(1e-3))
    kl_anneal_epochs: int = 10

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.kl_anneal_epochs < 0:
            raise ConfigError(f"kl_anneal_epochs must be >= 0, got {self.kl_anneal_epochs}")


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


TRACKER_PHASES = ("siamcar", "gaussian", "evidential", "verify")


def tracker_optim(lr0: float = 1e-2, optimizer: str = "sgd_classic") -> OptimConfig:
    """A tracker stage's default optimiser: :func:`adamw_cosine`'s recipe (momentum / beta1 0.9, weight
    decay 1e-4, cosine-annealed to 1 % without warm-up) with ``optimizer``, SGD with classical momentum as
    the appendix (``adam`` trains the verification head)."""
    return replace(adamw_cosine(lr0), optimizer=optimizer)


@dataclass
class TrackerStageConfig:
    """One tracker stage (module docs); ``optim`` is its optimiser and schedule (weight decay on every
    parameter; ``decay: siamcar`` counts in epochs); ``epochs`` (with ``pairs_per_epoch``) replaces
    ``max_steps`` when set."""

    phase: str = "siamcar"
    max_steps: int = 300
    epochs: int | None = None
    pairs_per_epoch: int | None = None
    batch_size: int = 32
    optim: OptimConfig = field(default_factory=tracker_optim)
    train_backbone: bool = False
    backbone_from_epoch: int = 0
    backbone_lr_scale: float = 1.0
    kl_anneal_fraction: float = 0.25

    def __post_init__(self) -> None:
        if self.phase not in TRACKER_PHASES:
            raise ConfigError(f"tracker stage phase must be one of {TRACKER_PHASES}, got {self.phase!r}")
        if self.max_steps < 1 or self.batch_size < 1 or not 0 <= self.kl_anneal_fraction <= 1:
            raise ConfigError(
                f"tracker stage: max_steps, batch_size >= 1, kl_anneal_fraction in [0, 1]; got {self}"
            )
        if (self.epochs is None) != (self.pairs_per_epoch is None) or (self.epochs or 1) < 1:
            raise ConfigError(
                f"tracker stage {self.phase}: epochs and pairs_per_epoch go together (both >= 1), got "
                f"{self.epochs} and {self.pairs_per_epoch}"
            )
        if self.epochs is None and (self.optim.decay == "siamcar" or self.backbone_from_epoch):
            raise ConfigError(
                f"tracker stage {self.phase}: optim.decay=siamcar and backbone_from_epoch count in epochs; "
                "set epochs and pairs_per_epoch"
            )
        if self.backbone_lr_scale <= 0 or self.backbone_from_epoch < 0:
            raise ConfigError(f"tracker stage {self.phase}: backbone_lr_scale > 0, backbone_from_epoch >= 0")

    @property
    def steps_per_epoch(self) -> int:
        """Optimiser steps per epoch (``max_steps`` without epochs)."""
        return self.max_steps if self.epochs is None else math.ceil(self.pairs_per_epoch / self.batch_size)

    @property
    def total_steps(self) -> int:
        """Optimiser steps of the whole stage."""
        return self.max_steps if self.epochs is None else self.epochs * self.steps_per_epoch
