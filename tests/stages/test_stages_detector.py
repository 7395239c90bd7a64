"""The three detector stages on random 64x64 batches: schedules applied, EMA, what each stage trains."""

from __future__ import annotations

import csv as csv_module

import lightning as L
import pytest
import torch
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.loggers import CSVLogger
from torch.utils.data import DataLoader

from uavfuse.detector import YOLOv5
from uavfuse.errors import ConfigError
from uavfuse.stages.baseline import BaselineStage, DetectorStageConfig
from uavfuse.stages.common import OptimConfig, StepSchedule
from uavfuse.stages.evidential import EvidentialConfig, EvidentialStage
from uavfuse.stages.gaussian import GaussianConfig, GaussianStage
from uavfuse.workflow.training import stage_strategy

pytestmark = pytest.mark.slow  # trains detector stages

ANCHORS = [[[6, 6], [8, 8], [10, 10]], [[12, 12], [16, 16], [20, 20]]]
TARGETS = torch.tensor(
    [[0, 0, 32, 32, 8, 8], [1, 0, 20, 40, 10, 6], [3, 0, 50, 12, 6, 6]], dtype=torch.float32
)


def loader(n: int = 8) -> DataLoader:
    g = torch.Generator().manual_seed(0)
    batches = [{"images": torch.randn(4, 3, 64, 64, generator=g), "targets": TARGETS} for _ in range(n)]
    return DataLoader(batches, batch_size=None)


def tiny(**heads) -> YOLOv5:
    torch.manual_seed(0)
    return YOLOv5.variant("tiny", levels=(3, 4), anchors=ANCHORS, **heads)


def fit(stage: L.LightningModule, steps: int, callbacks=(), **trainer_args) -> L.Trainer:
    trainer = L.Trainer(
        max_steps=steps,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=list(callbacks),
        **{"logger": False, **trainer_args},
    )
    trainer.fit(stage, train_dataloaders=loader())
    return trainer


class RecordLR(Callback):
    """Learning rate and momentum of every group right before each optimizer step."""

    def __init__(self) -> None:
        self.lr: list[dict[str, float]] = []
        self.momentum: list[float] = []

    def on_before_optimizer_step(self, trainer, pl_module, optimizer) -> None:
        self.lr.append({g["name"]: g["lr"] for g in optimizer.param_groups})
        g = optimizer.param_groups[0]
        self.momentum.append(g["betas"][0] if "betas" in g else g["momentum"])


class Snapshot(Callback):
    """The training model's state at the start of optimizer step ``step``."""

    def __init__(self, step: int) -> None:
        self.step, self.state = step, None

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step == self.step and self.state is None:
            self.state = {k: v.clone() for k, v in pl_module.model.state_dict().items()}


def changed(before: dict, after: dict) -> set[str]:
    return {k for k in before if not torch.equal(before[k], after[k])}


def test_baseline_applies_warmup_and_decay_and_keeps_ema():
    optim = OptimConfig(warmup_epochs=0, warmup_min_steps=3)
    cfg = DetectorStageConfig(epochs=None, max_steps=6, optim=optim, ema_tau=2.0)
    stage = BaselineStage(tiny(), cfg, steps_per_epoch=8)
    record = RecordLR()
    trainer = fit(stage, 6, [record])
    sched = StepSchedule(optim, 6, 3)
    for step, lrs in enumerate(record.lr):
        assert lrs["decay"] == pytest.approx(sched.group_lr(step, 0.01, is_bias=False))
        assert lrs["norm"] == pytest.approx(sched.group_lr(step, 0.01, is_bias=False))
        assert lrs["bias"] == pytest.approx(sched.group_lr(step, 0.01, is_bias=True))
        assert record.momentum[step] == pytest.approx(sched.momentum(step))
    assert record.lr[0]["decay"] == 0.0 and record.lr[0]["bias"] == pytest.approx(0.1)
    assert trainer.global_step == 6 and stage.ema.updates == 6
    assert changed(stage.ema.module.state_dict(), stage.model.state_dict())  # averaged, not a copy


def test_gaussian_head_phase_trains_only_var_then_everything():
    cfg = GaussianConfig(epochs=None, max_steps=2, head_max_steps=2, head_lr=1e-3)
    stage = GaussianStage(tiny(gaussian=True), cfg, steps_per_epoch=8)
    assert stage.total_steps == 4
    start = {k: v.clone() for k, v in stage.model.state_dict().items()}
    at_switch, record = Snapshot(2), RecordLR()
    fit(stage, 4, [at_switch, record])
    head_phase = changed(start, at_switch.state)
    assert head_phase and all(k.startswith("model.24.var.") for k in head_phase)
    assert {k.split(".")[0] for k in changed(at_switch.state, stage.model.state_dict())} == {"model"}
    assert any(k.startswith("model.0.") for k in changed(at_switch.state, stage.model.state_dict()))
    for step in (0, 1):
        assert all(lr == (1e-3 if name.startswith("var_") else 0.0) for name, lr in record.lr[step].items())
    cosine = StepSchedule(cfg.optim, 2, 0)
    assert list(record.lr[3].values()) == pytest.approx([cosine.group_lr(1, 1e-4, is_bias=False)] * 5)


def test_evidential_trains_only_the_evidence_head_with_annealed_kl():
    cfg = EvidentialConfig(epochs=None, max_steps=4, kl_anneal_epochs=1, ema_tau=2.0)
    stage = EvidentialStage(tiny(gaussian=True, evidential=True), cfg, steps_per_epoch=3)
    start = {k: v.clone() for k, v in stage.model.state_dict().items()}
    weights: list[float] = []
    loss_forward = stage.loss_fn.forward

    def recording(out, targets, *, kl_weight=None):
        weights.append(kl_weight)
        return loss_forward(out, targets, kl_weight=kl_weight)

    stage.loss_fn.forward = recording
    fit(stage, 4)
    assert weights == pytest.approx([0.0, 1 / 3, 2 / 3, 1.0])  # min(1, (step / 3) / 1)
    for state in (stage.model.state_dict(), stage.ema.module.state_dict()):
        diff = changed(start, state)
        assert diff and all(k.startswith("model.24.evi.") for k in diff)  # BN statistics untouched too


def test_stage_models_must_have_their_heads():
    with pytest.raises(ConfigError, match="gaussian=True"):
        GaussianStage(tiny(), GaussianConfig(), steps_per_epoch=4)
    with pytest.raises(ConfigError, match="evidential=True"):
        EvidentialStage(tiny(gaussian=True), EvidentialConfig(), steps_per_epoch=4)
    with pytest.raises(ConfigError, match="does not fit"):
        BaselineStage(tiny(), DetectorStageConfig(epochs=None, max_steps=50), steps_per_epoch=4)


def test_a_fit_is_the_bare_recipe_bit_for_bit(tmp_path):
    """Lightning's fit of the baseline stage computes exactly, bit for bit, the recipe written out by hand
    (schedule, channels-last forward, loss seeded per step, zero_grad, backward, norm clipping, SGD step,
    EMA update), whether or not a step logs; the stage hands Lightning its scalars on the steps Lightning
    writes to the logger only, and the logger still gets every one of those."""
    optim = OptimConfig(warmup_epochs=0, warmup_min_steps=3)
    cfg = DetectorStageConfig(epochs=None, max_steps=6, optim=optim, ema_tau=2.0)
    stage = BaselineStage(tiny(), cfg, steps_per_epoch=8, seed=3)
    calls, log = [], stage.log
    stage.log = lambda name, value, **kw: (calls.append((stage.global_step, name)), log(name, value, **kw))
    csv = CSVLogger(tmp_path, name="", version="")
    fit(stage, 6, gradient_clip_val=cfg.grad_clip, log_every_n_steps=2, logger=csv)
    assert sorted({step for step, name in calls}) == [1, 3, 5] and len(calls) == 3 * 4  # loss + 3 parts
    rows = list(csv_module.DictReader((tmp_path / "metrics.csv").open()))
    assert [int(r["step"]) for r in rows if r["train/loss"]] == [1, 3, 5]  # Lightning's every-2nd steps

    ref = BaselineStage(tiny(), cfg, steps_per_epoch=8, seed=3)
    model, loss_fn = ref.model.to(memory_format=torch.channels_last).train(), ref.loss_fn
    ref.ema.module.to(memory_format=torch.channels_last)
    optimizer = ref.configure_optimizers()
    params = [p for group in optimizer.param_groups for p in group["params"]]
    for step, batch in zip(range(6), loader(), strict=False):
        ref.schedule.apply(optimizer, step)
        out = model(batch["images"].contiguous(memory_format=torch.channels_last))
        loss_fn.generator = torch.Generator().manual_seed(3 * 1_000_003 + step * 7919 + step)
        total, _ = loss_fn(out, batch["targets"])
        optimizer.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        optimizer.step()
        ref.ema.update(model)
    assert not changed(ref.model.state_dict(), stage.model.state_dict())
    assert not changed(ref.ema.module.state_dict(), stage.ema.module.state_dict())


@pytest.mark.parametrize("which", ["baseline", "gaussian", "evidential"])
def test_every_stage_trains_under_ddp_as_without_it(which):
    """One CPU process under DDP (gloo) with the strategy and sampler setting its trainer gets
    (``uavfuse.workflow.training``): the same weights as without DDP."""
    optim = OptimConfig(warmup_epochs=0, warmup_min_steps=1)
    builders = {
        "baseline": lambda: BaselineStage(
            tiny(), DetectorStageConfig(epochs=None, max_steps=3, optim=optim), steps_per_epoch=8
        ),
        "gaussian": lambda: GaussianStage(
            tiny(gaussian=True),
            GaussianConfig(epochs=None, max_steps=2, head_max_steps=1, optim=optim),
            steps_per_epoch=8,
        ),
        "evidential": lambda: EvidentialStage(
            tiny(gaussian=True, evidential=True),
            EvidentialConfig(epochs=None, max_steps=3, optim=optim),
            steps_per_epoch=8,
        ),
    }
    plain, ddp = builders[which](), builders[which]()
    assert stage_strategy("ddp", ddp) == ("ddp_find_unused_parameters_true" if which == "gaussian" else "ddp")
    assert stage_strategy("auto", ddp) == "auto"
    fit(plain, 3, accelerator="cpu")
    ddp_trainer = dict(devices=1, strategy=stage_strategy("ddp", ddp), use_distributed_sampler=False)
    try:
        fit(ddp, 3, accelerator="cpu", **ddp_trainer)
    finally:  # later tests in this process must not see a process group (samplers and loggers read it)
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
    assert not changed(plain.model.state_dict(), ddp.model.state_dict())
