"""Time the CPU demo's baseline training step through Lightning against a bare loop of the same step.

Run: ``.venv/bin/python benchmarks/bench_train_step.py [--steps 40] [--warmup 8] [--rounds 2]
[--threads 1 2] [--mlflow] [--profile]``.

The model, stage recipe, batch size, crop and precision come from the composed CPU-demo config
(``conf/config.yaml`` with ``experiment=default``: model=tiny, train=demo). One fixed batch of
``train.baseline.batch_size`` random ``data.train_crop``-px images, one drone box each, feeds both:

- bare: LR schedule, forward (channels-last; bf16 autocast if the resolved precision is bf16), the
  stage's :class:`~uavfuse.detector.loss.DetectionLoss` with its per-step seeded generator, zero_grad,
  backward, gradient-norm clipping, the SGD step and the EMA update, in a plain Python loop;
- lightning: :class:`~uavfuse.stages.baseline.BaselineStage` through the study's Trainer
  (``uavfuse.workflow.training._trainer``: checkpoint callback, log cadence, precision, Lightning's bar
  when interactive) with the callbacks a stage adds (throughput, progress lines) on an in-memory
  loader yielding that batch (no data workers); ``--mlflow`` adds the study's MLflow logger (a
  temporary sqlite database) and its learning-rate monitor.

Both start from the same initial weights; each step is timed from one batch start to the next, the
first ``--warmup`` steps of every run excluded, ``--rounds`` runs of each loop alternated. Prints the
median (and mean) ms/step of each and the ratio lightning / bare, in wall-clock time and in this
process's CPU time (which other processes on a shared machine barely disturb), the precision
``train.precision`` resolved to and why, torch threads, and the CPU model and its relevant flags.
``--profile`` adds Lightning's simple profiler table (time per hook). A script, not a test.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from contextlib import nullcontext
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from lightning.pytorch.callbacks import Callback
from torch.utils.data import DataLoader

from uavfuse.config import register_configs
from uavfuse.detector.precision import cpu_summary
from uavfuse.stages.baseline import BaselineStage
from uavfuse.stages.progress import StageProgress
from uavfuse.workflow import training

CONF = Path(__file__).resolve().parents[1] / "conf"
MODALITY = "infrared"
STEPS_PER_EPOCH = 100  # only fixes warm-up given in epochs; the demo's warm-up is in steps


class _Boxes:
    """What ``resolve_anchors`` reads from a datamodule: the training boxes' sizes in pixels."""

    def __init__(self, wh: np.ndarray) -> None:
        self.wh = wh

    def train_box_wh(self) -> np.ndarray:
        return self.wh


def clocks() -> tuple[float, float]:
    """Wall-clock and CPU seconds of this process (all its threads)."""
    return time.perf_counter(), time.process_time()


class StepTimes(Callback):
    """:func:`clocks` at every training batch start and at the end of training."""

    def __init__(self) -> None:
        self.marks: list[tuple[float, float]] = []

    def on_train_batch_start(self, trainer: Any, module: Any, batch: Any, idx: int) -> None:
        self.marks.append(clocks())

    def on_train_end(self, trainer: Any, module: Any) -> None:
        self.marks.append(clocks())


def demo_settings(mlflow_uri: str | None) -> training.Settings:
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config")
    cfg.data.num_workers = 0
    cfg.logger.enabled = mlflow_uri is not None
    cfg.logger.tracking_uri = mlflow_uri
    return training.parse_settings(cfg)


def make_batch(settings: training.Settings, seed: int = 0) -> dict[str, torch.Tensor]:
    """``batch_size`` random crop-sized images with one 6-30 px box each (image, class, cx, cy, w, h)."""
    g = torch.Generator().manual_seed(seed)
    n = settings.train.baseline.batch_size
    size = settings.data.train_crop
    images = torch.rand(n, 3, size, size, generator=g)
    wh = 6 + 24 * torch.rand(n, 2, generator=g)
    centre = wh / 2 + (size - wh) * torch.rand(n, 2, generator=g)
    targets = torch.cat((torch.arange(n)[:, None], torch.zeros(n, 1), centre, wh), dim=1)
    return {"images": images, "targets": targets.float()}


def step_ms(marks: list[tuple[float, float]], warmup: int) -> list[tuple[float, float]]:
    """(wall, CPU) milliseconds of each step after the first ``warmup``, from consecutive marks."""
    return [tuple(row) for row in 1e3 * np.diff(np.asarray(marks), axis=0)[warmup:]]


def bare_loop(
    stage: BaselineStage, batch: dict[str, torch.Tensor], steps: int, bf16: bool
) -> list[tuple[float, float]]:
    """The stage's step without Lightning, on the stage's own model, loss, schedule and EMA."""
    model, loss_fn, ema, cfg = stage.model, stage.loss_fn, stage.ema, stage.cfg
    model.to(memory_format=torch.channels_last).train()
    ema.module.to(memory_format=torch.channels_last)
    optimizer = stage.configure_optimizers()
    params = [p for group in optimizer.param_groups for p in group["params"]]
    images = batch["images"].contiguous(memory_format=torch.channels_last)
    amp = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else nullcontext()
    marks = []
    for step in range(steps):
        marks.append(clocks())
        stage.schedule.apply(optimizer, step)
        with amp:
            out = model(images)
            seed = stage.seed * 1_000_003 + step * 7919 + step  # batch_idx = step: one epoch
            loss_fn.generator = torch.Generator().manual_seed(seed)
            total, _ = loss_fn(out, batch["targets"])
        optimizer.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        optimizer.step()
        ema.update(model)
    marks.append(clocks())
    return marks


def lightning_loop(
    settings: training.Settings, stage: BaselineStage, batch: dict, steps: int, profile: bool
) -> list[tuple[float, float]]:
    timer = StepTimes()
    with tempfile.TemporaryDirectory() as tmp:
        if profile:
            settings = replace(settings, trainer=replace(settings.trainer, profiler="simple"))
        logger = training._logger(settings, Path(tmp), "bench", {}, {}) if settings.logger.enabled else None
        trainer = training._trainer(
            settings,
            Path(tmp),
            max_steps=steps,
            max_epochs=-1,
            logger=logger,
            callbacks=[training._Throughput(), StageProgress("bench", stage.stage), timer],
            accumulate=stage.cfg.accumulate,
            grad_clip=stage.cfg.grad_clip,
            validate=False,
        )
        trainer.fit(stage, train_dataloaders=DataLoader([batch] * steps, batch_size=None))
    return timer.marks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40, help="timed steps per loop, after the warm-up")
    ap.add_argument("--warmup", type=int, default=8, help="untimed steps first")
    ap.add_argument("--rounds", type=int, default=2, help="bare and lightning runs, alternated")
    ap.add_argument("--threads", type=int, nargs="+", default=[1])
    ap.add_argument("--mlflow", action="store_true", help="log to a temporary MLflow database")
    ap.add_argument("--profile", action="store_true", help="print Lightning's simple profiler table")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        settings = demo_settings(f"sqlite:///{tmp}/mlflow.db" if args.mlflow else None)
        setting = settings.train.precision
        precision = training.train_precision(settings, MODALITY)
        settings = replace(settings, train=replace(settings.train, precision=precision.value))
        batch = make_batch(settings)
        wh = batch["targets"][:, 4:6].numpy()
        torch.manual_seed(0)
        anchors = training.resolve_anchors(settings.model, _Boxes(wh), 0)
        model = training.baseline_model(settings.model, anchors)
        cfg = settings.train.baseline
        total = args.warmup + args.steps
        print(f"CPU: {cpu_summary()}")
        print(f"precision: {precision.value} (train.precision={setting}: {precision.reason})")
        print(
            f"model {settings.model.name} (width {settings.model.width_multiple}, levels "
            f"{settings.model.levels}), batch {cfg.batch_size}x3x{settings.data.train_crop}x"
            f"{settings.data.train_crop}, {args.steps} timed steps after {args.warmup} warm-up"
        )
        for threads in args.threads:
            torch.set_num_threads(threads)
            times: dict[str, list[tuple[float, float]]] = {"bare": [], "lightning": []}
            for _ in range(args.rounds):  # alternate the loops so that load from other processes hits both
                for name, steps in times.items():
                    stage = BaselineStage(copy.deepcopy(model), cfg, steps_per_epoch=STEPS_PER_EPOCH)
                    if name == "bare":
                        marks = bare_loop(stage, batch, total, precision.value == "bf16-mixed")
                    else:
                        marks = lightning_loop(settings, stage, batch, total, args.profile)
                    steps += step_ms(marks, args.warmup)
            count = len(times["bare"])
            print(f"threads {torch.get_num_threads()}, {count} steps each: median (mean) ms/step")
            for column, clock in enumerate(("wall", "CPU")):
                bare, lit = (np.asarray(times[n])[:, column] for n in ("bare", "lightning"))
                print(
                    f"  {clock:>4}: bare {np.median(bare):6.1f} ({bare.mean():6.1f}), lightning "
                    f"{np.median(lit):6.1f} ({lit.mean():6.1f}); lightning/bare "
                    f"{np.median(lit) / np.median(bare):.3f}x ({lit.mean() / bare.mean():.3f}x)"
                )


if __name__ == "__main__":
    main()
