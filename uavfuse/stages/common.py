"""Optimisation pieces shared by the training stages: EMA, parameter groups, optimisers, LR schedule.

Everything is a function of the optimizer step counter, so a run resumed from a checkpoint at step
``t`` continues exactly where it stopped (nothing here keeps hidden state besides :class:`ModelEMA`,
whose state goes into the Lightning checkpoint).

Learning rate (YOLOv5's recipe, but tied to the step budget instead of the epoch counter, DESIGN.md §8):
with ``x = min(step, total) / total`` the decay factor is
``linear: lf(x) = (1 - x)(1 - lrf) + lrf`` or ``cosine: lf(x) = lrf + (1 - lrf)(1 + cos(pi x)) / 2``
(``constant: lf = 1``), so ``lr(0) = lr0`` and ``lr(total) = lr0 * lrf``; ``siamcar`` is SiamCAR's
epoch-wise schedule (:func:`siamcar_factor`: a geometric warm-up from ``lr0 / 5``, then log-spaced down
to ``lr0 * lrf``; SiamCAR's own ``lrf`` is 0.1). During the first ``W`` warm-up steps
(``r = step / W``) every group ramps linearly from 0 to ``lr0 * lf(x)`` except the bias group, which
falls from ``warmup_bias_lr`` to it; SGD momentum (Adam's beta1) ramps from ``warmup_momentum`` to
``momentum``. ``W = max(round(warmup_epochs * steps_per_epoch), warmup_min_steps)`` as in YOLOv5 (its
minimum of 100 iterations is the §8 "warm-up in steps" guard for short schedules).

EMA (YOLOv5's ModelEMA): after update ``t`` (1-based) ``ema <- d_t ema + (1 - d_t) model`` with
``d_t = decay (1 - exp(-t / tau))`` for every floating-point parameter and buffer (batch-norm statistics,
and constants such as the strides); integer buffers are copied. It is our own because torch's
``AveragedModel`` has no ramped decay over buffers with a checkpointable update count in one object; the
update is one ``lerp_`` over all tensors at once (``torch._foreach_lerp_``, as torch's optimisers do:
the arithmetic of a loop of ``lerp_`` at half the cost of one over the state_dict), so an entry that
equals the model's stays bit-identical (frozen parameters do not drift).
"""

from __future__ import annotations

import copy
import logging
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from uavfuse.errors import ConfigError

DECAYS = ("linear", "cosine", "constant", "siamcar")
OPTIMIZERS = ("sgd", "adamw", "adam", "sgd_classic")
SIAMCAR_WARMUP_EPOCHS, SIAMCAR_WARMUP_START = 5, 0.2  # SiamCAR's: lr0 / 5 → lr0 over the first 5 epochs


@dataclass
class OptimConfig:
    """Optimiser and LR schedule of one stage (DESIGN.md §3 values are the baseline's defaults)."""

    optimizer: str = "sgd"
    lr0: float = 0.01
    lrf: float = 0.01
    momentum: float = 0.937
    weight_decay: float = 5e-4
    decay: str = "linear"
    warmup_epochs: float = 3.0
    warmup_min_steps: int = 100
    warmup_bias_lr: float | None = 0.1
    warmup_momentum: float | None = 0.8

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ConfigError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.decay not in DECAYS:
            raise ConfigError(f"decay must be one of {DECAYS}, got {self.decay!r}")
        if not (self.lr0 > 0 and 0 < self.lrf <= 1):
            raise ConfigError(f"need lr0 > 0 and 0 < lrf <= 1, got lr0={self.lr0}, lrf={self.lrf}")
        if self.warmup_epochs < 0 or self.warmup_min_steps < 0:
            raise ConfigError("warmup_epochs and warmup_min_steps must be >= 0")


def adamw_cosine(lr0: float) -> OptimConfig:
    """AdamW (beta1 0.9, weight decay 1e-4) cosine-annealed to 1 % without warm-up: the fine-tuning
    recipe of the Gaussian and evidential stages (DESIGN.md §3)."""
    return OptimConfig(
        optimizer="adamw",
        lr0=lr0,
        lrf=0.01,
        momentum=0.9,
        weight_decay=1e-4,
        decay="cosine",
        warmup_epochs=0.0,
        warmup_min_steps=0,
        warmup_bias_lr=None,
        warmup_momentum=None,
    )


def steps_per_epoch(samples: int, batch_size: int, accumulate: int = 1) -> int:
    """Optimizer steps in one pass over ``samples`` training samples: the loader's batches
    (``ceil(samples / batch_size)``, the last one partial; no training loader drops it) in groups of
    ``accumulate``, a partial group at the end of the epoch stepping too (Lightning's rule)."""
    return math.ceil(math.ceil(samples / batch_size) / accumulate)


def resolve_steps(epochs: float | None, max_steps: int | None, steps_per_epoch: int, what: str) -> int:
    """Optimizer-step budget: ``max_steps`` when given, else ``round(epochs * steps_per_epoch)``."""
    if steps_per_epoch < 1:
        raise ConfigError(f"{what}: the training split yields no batch (steps_per_epoch = {steps_per_epoch})")
    steps = max_steps if max_steps is not None else round((epochs or 0) * steps_per_epoch)
    if steps < 1:
        raise ConfigError(
            f"{what}: budget must be at least one step (epochs={epochs}, max_steps={max_steps})"
        )
    return int(steps)


def warmup_steps(cfg: OptimConfig, steps_per_epoch: int, total_steps: int) -> int:
    """``max(round(warmup_epochs * steps_per_epoch), warmup_min_steps)``; must leave room to decay."""
    steps = max(round(cfg.warmup_epochs * steps_per_epoch), cfg.warmup_min_steps)
    if steps >= total_steps and steps > 0:
        raise ConfigError(
            f"warm-up of {steps} steps does not fit the budget of {total_steps} steps; "
            "lower warmup_epochs / warmup_min_steps or raise the budget"
        )
    return steps


def decay_factor(
    step: int, total_steps: int, lrf: float, decay: str, steps_per_epoch: int | None = None
) -> float:
    """``lf(x)`` of the module docs at ``x = min(step, total) / total``: 1 at step 0 (``siamcar``: 0.2),
    ``lrf`` at the end; ``siamcar`` counts in epochs of ``steps_per_epoch`` steps (:func:`siamcar_factor`)."""
    if decay == "siamcar":
        if steps_per_epoch is None:
            raise ConfigError("decay siamcar counts in epochs: it needs steps_per_epoch")
        return siamcar_factor(step, total_steps, lrf, steps_per_epoch)
    x = min(max(step, 0), total_steps) / total_steps
    if decay == "linear":
        return (1.0 - x) * (1.0 - lrf) + lrf
    if decay == "cosine":
        return lrf + (1.0 - lrf) * (1.0 + math.cos(math.pi * x)) / 2.0
    if decay == "constant":
        return 1.0
    raise ConfigError(f"decay must be one of {DECAYS}, got {decay!r}")


def siamcar_factor(step: int, total_steps: int, lrf: float, steps_per_epoch: int) -> float:
    """SiamCAR's factor, constant within an epoch: of ``E = ceil(total_steps / steps_per_epoch)`` epochs,
    epoch ``e = min(step // steps_per_epoch, E - 1)`` gets ``0.2 ** (1 - e / 5)`` in the warm-up (the first
    :data:`SIAMCAR_WARMUP_EPOCHS`, from :data:`SIAMCAR_WARMUP_START`), then ``lrf ** ((e - 5) / (E - 6))``:
    log-spaced from 1 at epoch 5 to ``lrf`` at the last (1 throughout when that is epoch 5)."""
    epochs = math.ceil(total_steps / steps_per_epoch)
    epoch = min(max(step, 0) // steps_per_epoch, epochs - 1)
    if epoch < SIAMCAR_WARMUP_EPOCHS:
        return SIAMCAR_WARMUP_START ** (1 - epoch / SIAMCAR_WARMUP_EPOCHS)
    decay = epochs - SIAMCAR_WARMUP_EPOCHS
    return lrf ** ((epoch - SIAMCAR_WARMUP_EPOCHS) / (decay - 1)) if decay > 1 else 1.0


@dataclass(frozen=True)
class StepSchedule:
    """Learning rate and momentum of every parameter group as a function of the optimizer step;
    ``steps_per_epoch`` is the epoch the ``siamcar`` decay counts in (required by it)."""

    cfg: OptimConfig
    total_steps: int
    warmup: int
    steps_per_epoch: int | None = None

    def group_lr(self, step: int, base_lr: float, is_bias: bool) -> float:
        """LR of a group whose un-warmed value is ``base_lr * lf(x)`` at optimizer step ``step``."""
        factor = decay_factor(step, self.total_steps, self.cfg.lrf, self.cfg.decay, self.steps_per_epoch)
        target = base_lr * factor
        if step >= self.warmup:
            return target
        r = step / self.warmup
        start = self.cfg.warmup_bias_lr if (is_bias and self.cfg.warmup_bias_lr is not None) else 0.0
        return start + r * (target - start)

    def momentum(self, step: int) -> float:
        if step >= self.warmup or self.cfg.warmup_momentum is None:
            return self.cfg.momentum
        r = step / self.warmup
        return self.cfg.warmup_momentum + r * (self.cfg.momentum - self.cfg.warmup_momentum)

    def apply(self, optimizer: torch.optim.Optimizer, step: int, base_lr: float | None = None) -> None:
        """Set ``lr`` and momentum / beta1 of every group for ``step``; the un-warmed LR is each group's
        ``base_lr`` entry, or ``base_lr`` for all groups when given."""
        momentum = self.momentum(step)
        for group in optimizer.param_groups:
            lr = group["base_lr"] if base_lr is None else base_lr
            group["lr"] = self.group_lr(step, lr, group.get("kind") == "bias")
            if "betas" in group:
                group["betas"] = (momentum, group["betas"][1])
            elif "momentum" in group:
                group["momentum"] = momentum


_NORM_TYPES = (nn.modules.batchnorm._BatchNorm, nn.GroupNorm, nn.LayerNorm)


def param_groups(
    module: nn.Module,
    weight_decay: float,
    lr: float,
    include: Callable[[str], bool] = lambda name: True,
    *,
    tag: str = "",
    trainable_only: bool = True,
) -> list[dict[str, Any]]:
    """YOLOv5's three groups over the included parameters of ``module`` (only those with
    ``requires_grad`` unless ``trainable_only`` is False): ``decay`` (conv and linear weights,
    ``weight_decay``), ``norm`` (normalisation weights, no decay) and ``bias`` (all biases, no decay,
    warm-up from ``warmup_bias_lr``). Empty groups are dropped. Each group carries ``base_lr = lr``,
    ``kind`` and ``name`` (``tag`` + kind, for stages with several sets of groups).
    """
    buckets: dict[str, list[nn.Parameter]] = {"decay": [], "norm": [], "bias": []}
    for mod_name, mod in module.named_modules():
        for p_name, param in mod.named_parameters(recurse=False):
            full = f"{mod_name}.{p_name}" if mod_name else p_name
            if (trainable_only and not param.requires_grad) or not include(full):
                continue
            kind = "bias" if p_name == "bias" else "norm" if isinstance(mod, _NORM_TYPES) else "decay"
            buckets[kind].append(param)
    return [
        {
            "params": params,
            "weight_decay": weight_decay if kind == "decay" else 0.0,
            "base_lr": lr,
            "lr": lr,
            "kind": kind,
            "name": f"{tag}{kind}",
        }
        for kind, params in buckets.items()
        if params
    ]


def build_optimizer(groups: list[dict[str, Any]], cfg: OptimConfig) -> torch.optim.Optimizer:
    """SGD (Nesterov), AdamW, Adam or ``sgd_classic`` (SGD with classical momentum: SiamCAR's) over
    ``groups`` (from :func:`param_groups`, or a stage's own, each with its ``weight_decay``); beta1 =
    momentum."""
    if not groups:
        raise ConfigError("no trainable parameters to optimise")
    if cfg.optimizer in ("sgd", "sgd_classic"):
        return torch.optim.SGD(groups, lr=cfg.lr0, momentum=cfg.momentum, nesterov=cfg.optimizer == "sgd")
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(groups, lr=cfg.lr0, betas=(cfg.momentum, 0.999))
    if cfg.optimizer == "adam":
        return torch.optim.Adam(groups, lr=cfg.lr0, betas=(cfg.momentum, 0.999))
    raise ConfigError(f"optimizer must be one of {OPTIMIZERS}, got {cfg.optimizer!r}")


class ModelEMA:
    """Exponential moving average of a model's state (see module docs); ``module`` is the averaged copy,
    kept in eval mode with gradients off. ``updates`` counts :meth:`update` calls.

    Hand-written rather than Lightning's ``EMAWeightAveraging``: YOLOv5's EMA ramps its decay with the
    update count (d_t above) and averages the batch-norm buffers too, and the stages validate and save
    the averaged copy while the trained weights stay in place; Lightning's callback applies one
    constant decay and swaps the averaged weights into the module."""

    def __init__(self, model: nn.Module, decay: float = 0.9999, tau: float = 2000.0, updates: int = 0):
        if not (0.0 <= decay < 1.0) or tau <= 0:
            raise ConfigError(f"EMA needs 0 <= decay < 1 and tau > 0, got decay={decay}, tau={tau}")
        self.module = copy.deepcopy(model).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.decay = decay
        self.tau = tau
        self.updates = updates

    def decay_at(self, updates: int) -> float:
        """``d_t = decay (1 - exp(-t / tau))``."""
        return self.decay * (1.0 - math.exp(-updates / self.tau))

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """One EMA step towards ``model``, whose parameters and buffers match ``module``'s one to one
        (the model it copied, in any memory format)."""
        self.updates += 1
        weight = 1.0 - self.decay_at(self.updates)
        pairs = zip(_tensors(self.module), _tensors(model), strict=True)
        floating, integer = [], []
        for pair in pairs:
            (floating if pair[0].is_floating_point() else integer).append(pair)
        torch._foreach_lerp_([e for e, _ in floating], [m for _, m in floating], weight)
        for ema_value, value in integer:
            ema_value.copy_(value)

    def state_dict(self) -> dict[str, Any]:
        return {"updates": self.updates, "module": self.module.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.updates = int(state["updates"])
        self.module.load_state_dict(state["module"])


def _tensors(module: nn.Module) -> list[torch.Tensor]:
    return [*module.parameters(), *module.buffers()]


def set_frozen_norm_eval(module: nn.Module) -> None:
    """Put every normalisation layer whose parameters are all frozen into eval mode (fixed statistics)."""
    for mod in module.modules():
        if isinstance(mod, _NORM_TYPES) and not any(p.requires_grad for p in mod.parameters()):
            mod.eval()


# Lines Lightning prints for every training stage: an advertisement, the same device banner each time and
# why fit stopped (the budget was reached: the stage's final line says so).
LIGHTNING_BANNERS = (
    "💡",
    "GPU available:",
    "TPU available:",
    "HPU available:",
    "Using bfloat16",
    "Using 16bit",
    "`Trainer.fit` stopped:",
    "Initializing distributed:",
    "-" * 100 + "\ndistributed_backend=",
)


def _no_banner(record: logging.LogRecord) -> bool:
    return not str(record.getMessage()).startswith(LIGHTNING_BANNERS)


def quiet_lightning() -> None:
    """Keep the console to the stages' own lines (``uavfuse.console``): drop Lightning's per-stage
    banners (:data:`LIGHTNING_BANNERS`), a deprecation warning raised inside its own pytree helper, its
    warning that an epoch has fewer batches than ``log_every_n_steps`` (it counts logged steps over the
    whole run, not per epoch, so a short epoch loses nothing) and MLflow's INFO lines on setting up its
    database; every other warning and error stays. Call once per process (the CLI, and each
    stream-building worker)."""
    for name in (
        "lightning.pytorch.utilities.rank_zero",
        "lightning.fabric.utilities.rank_zero",
        "lightning.fabric.utilities.distributed",
    ):
        logging.getLogger(name).addFilter(_no_banner)
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)")
    warnings.filterwarnings("ignore", message=r"The number of training batches \(\d+\) is smaller than")
    logging.getLogger("mlflow.store.db.utils").setLevel(logging.WARNING)
