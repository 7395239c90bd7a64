"""The training throughput a sweep plan divides by: given (``plan.images_per_s``) or measured here.

Measured per detector-stage phase and stream from a few real training steps, each the stage's own: its
network (:func:`~uavfuse.workflow.training.probe_network`: the stage's heads, random weights) on random
images at the stream's training input size with one drone box each, the parameters trainable that the
stage trains in that phase (its ``set_phase``; frozen normalisation layers in eval mode), the stage's
loss, backward and the stage's optimiser step, under autocast when the precision is mixed. One untimed
warm-up step, then the timed ones (CUDA synchronised around them). Data loading, the EMA update and
Lightning's loop are not timed, so the rate is an upper bound of what the stage reaches in training.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import torch
from omegaconf import DictConfig

from uavfuse.bench import device_name
from uavfuse.console import say
from uavfuse.detector import resolve_device
from uavfuse.errors import ConfigError
from uavfuse.workflow.budget import GATE, PhaseBudget, TrainingBudget
from uavfuse.workflow.settings import Settings
from uavfuse.workflow.training import STAGE_CLASSES, probe_network, train_precision

AUTOCAST = {"bf16-mixed": torch.bfloat16, "16-mixed": torch.float16}
BOX_PX = 16.0  # side of the one target box per image


def drone_targets(images: torch.Tensor) -> torch.Tensor:
    """One ``BOX_PX`` box at the centre of every image: targets [B, 6] ``(image, class, cx, cy, w, h)``."""
    batch, _, height, width = images.shape
    rows = [[i, 0.0, width / 2, height / 2, BOX_PX, BOX_PX] for i in range(batch)]
    return torch.tensor(rows, dtype=torch.float32, device=images.device)


def phase_images_per_s(
    settings: Settings,
    phase: PhaseBudget,
    *,
    device: torch.device,
    precision: str,
    batch: int,
    steps: int,
) -> float:
    """Images per second of ``steps`` training steps of ``phase`` (its stage and stream, ``settings``
    being that stream's) on ``device`` at ``batch`` images per step and Lightning ``precision``."""
    net, images = probe_network(settings, phase.stream, phase.stage, batch)
    stage_cfg = getattr(settings.train, phase.stage)
    try:  # the stage's own checks of its budget and schedule
        module = STAGE_CLASSES[phase.stage](net, stage_cfg, steps_per_epoch=phase.steps_per_epoch)
    except ConfigError as err:
        raise ConfigError(f"train.{phase.stage} of the {phase.stream} stream: {err}") from err
    module = module.to(device)
    module.set_phase(phase.start)
    module.train(True)
    optimizer = module.configure_optimizers()
    module.apply_schedule(optimizer, phase.start)
    images = images.to(device)
    targets = drone_targets(images)
    dtype = AUTOCAST.get(precision)
    kl_weight = module.kl_weight(phase.start)

    def step() -> None:
        cast = torch.autocast(device.type, dtype=dtype) if dtype is not None else contextlib.nullcontext()
        with cast:
            total, _ = module.loss_fn(module.model(images), targets, kl_weight=kl_weight)
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    step()
    sync()
    started = time.perf_counter()
    for _ in range(steps):
        step()
    sync()
    return batch * steps / (time.perf_counter() - started)


@dataclass(frozen=True)
class Rates:
    """Images per second per (stream, phase label) and how they were obtained."""

    per_phase: dict[tuple[str, str], float]
    source: str
    on_gpu: bool


def check_plan(plan: DictConfig) -> None:
    """ConfigError naming the ``plan`` key that is out of range."""
    if plan.images_per_s is not None and not plan.images_per_s > 0:
        raise ConfigError(f"plan.images_per_s must be > 0 (or null: measured here), got {plan.images_per_s}")
    for key in ("measure_batch", "measure_steps"):
        if int(plan[key]) < 1:
            raise ConfigError(f"plan.{key} must be >= 1, got {plan[key]}")


def training_rates(cfg: DictConfig, budget: TrainingBudget) -> Rates:
    """``plan.images_per_s`` for every detector phase, else each phase's rate measured here
    (:func:`phase_images_per_s`; ``plan.measure_steps`` steps of ``plan.measure_batch`` images on the
    CPU, of the stage's batch on a GPU)."""
    check_plan(cfg.plan)
    phases = [p for p in budget.phases if p.stage != GATE and p.steps > 0]
    given = cfg.plan.images_per_s
    if given is not None:
        rate = float(given)
        return Rates(
            {(p.stream, p.label): rate for p in phases}, f"{rate:g} (given: plan.images_per_s)", True
        )
    device = resolve_device("auto")
    steps = int(cfg.plan.measure_steps)
    on_gpu = device.type == "cuda"
    batch_note = "each stage's batch" if on_gpu else f"batch {int(cfg.plan.measure_batch)}"
    say(f"[plan] measuring training throughput on {device_name(device)}: {len(phases)} phases, {batch_note}")
    rates, precisions = {}, set()
    for phase in phases:
        settings = budget.settings[phase.stream]
        precision = train_precision(settings, phase.stream, device.type).value
        precisions.add(precision)
        batch = phase.batch if on_gpu else int(cfg.plan.measure_batch)
        rates[(phase.stream, phase.label)] = phase_images_per_s(
            settings, phase, device=device, precision=precision, batch=batch, steps=steps
        )
    source = (
        f"measured here per phase on {device_name(device)}, {batch_note}, {steps} timed steps after a "
        f"warm-up, precision {'/'.join(sorted(precisions))}"
    )
    if not on_gpu:
        source += " (a CPU figure: pass plan.images_per_s=<a GPU's> for GPU-hours)"
    return Rates(rates, source, on_gpu)
