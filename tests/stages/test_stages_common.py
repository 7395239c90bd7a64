import math

import pytest
import torch
from torch import nn

from uavfuse.errors import ConfigError
from uavfuse.stages.common import (
    ModelEMA,
    OptimConfig,
    StepSchedule,
    build_optimizer,
    decay_factor,
    param_groups,
    resolve_steps,
    set_frozen_norm_eval,
    warmup_steps,
)


def _net() -> nn.Module:
    return nn.Sequential(nn.Conv2d(3, 4, 3, bias=False), nn.BatchNorm2d(4), nn.Conv2d(4, 2, 1))


def test_ema_update_matches_hand_computation():
    torch.manual_seed(0)
    model = _net()
    ema = ModelEMA(model, decay=0.9, tau=2.0)
    start = {k: v.clone() for k, v in ema.module.state_dict().items()}
    with torch.no_grad():
        for p in model.parameters():
            p.add_(1.0)
        model[1].running_mean.add_(2.0)
        model[1].num_batches_tracked.fill_(7)
    ema.update(model)
    d1 = 0.9 * (1 - math.exp(-1 / 2.0))
    assert ema.updates == 1 and ema.decay_at(1) == pytest.approx(d1)
    state = ema.module.state_dict()
    for name, value in model.state_dict().items():
        if value.is_floating_point():
            torch.testing.assert_close(state[name], d1 * start[name] + (1 - d1) * value)
        else:
            assert torch.equal(state[name], value)
    # second update uses d_2 on the EMA state
    before = {k: v.clone() for k, v in state.items()}
    ema.update(model)
    d2 = 0.9 * (1 - math.exp(-2 / 2.0))
    w = model[0].weight
    torch.testing.assert_close(ema.module[0].weight, d2 * before["0.weight"] + (1 - d2) * w)


def test_ema_update_is_the_per_entry_lerp_bit_for_bit():
    """The one-call update equals ``lerp_`` entry by entry over the state_dict (the formula of the module
    docs), also after model and average were moved to channels-last (new buffer tensors)."""
    torch.manual_seed(0)
    model = _net()
    ema = ModelEMA(model, decay=0.9999, tau=2.0)
    model.to(memory_format=torch.channels_last)
    ema.module.to(memory_format=torch.channels_last)
    expected = {k: v.clone() for k, v in ema.module.state_dict().items()}
    for t in range(1, 4):
        model(torch.rand(2, 3, 8, 8))  # moves the batch-norm statistics and its counter
        with torch.no_grad():
            for p in model.parameters():
                p.add_(torch.randn_like(p))
        ema.update(model)
        weight = 1.0 - ema.decay_at(t)
        for name, value in model.state_dict().items():
            if value.is_floating_point():
                expected[name].lerp_(value.detach(), weight)
            else:
                expected[name].copy_(value)
    state = ema.module.state_dict()
    assert all(torch.equal(state[k], expected[k]) for k in expected)
    assert int(state["1.num_batches_tracked"]) == 3


def test_ema_keeps_frozen_entries_bit_identical_and_round_trips():
    model = _net()
    ema = ModelEMA(model, decay=0.9999, tau=5.0)
    for _ in range(3):
        ema.update(model)
    for name, value in model.state_dict().items():
        assert torch.equal(ema.module.state_dict()[name], value), name
    other = ModelEMA(_net(), decay=0.9999, tau=5.0)
    other.load_state_dict(ema.state_dict())
    assert other.updates == 3 and not any(p.requires_grad for p in other.module.parameters())
    assert not other.module.training


def test_decay_factor_limits():
    for decay in ("linear", "cosine"):
        assert decay_factor(0, 50, 0.01, decay) == pytest.approx(1.0)
        assert decay_factor(50, 50, 0.01, decay) == pytest.approx(0.01)
        assert decay_factor(80, 50, 0.01, decay) == pytest.approx(0.01)  # clamped past the budget
    assert decay_factor(25, 50, 0.01, "linear") == pytest.approx(0.505)
    assert decay_factor(25, 50, 0.01, "cosine") == pytest.approx(0.505)
    assert decay_factor(10, 40, 0.1, "cosine") == pytest.approx(0.1 + 0.9 * (1 + math.cos(math.pi / 4)) / 2)
    assert decay_factor(10, 40, 0.1, "constant") == 1.0


def test_siamcar_decay_counts_in_epochs():
    # 8 epochs of 10 steps: 0.2 ** (1 - e / 5) in epochs 0-4, then lrf ** ((e - 5) / (8 - 6)) in 5-7
    factor = lambda step: decay_factor(step, 80, 0.1, "siamcar", steps_per_epoch=10)  # noqa: E731
    assert [factor(s) for s in (0, 9, 10, 49)] == pytest.approx([0.2, 0.2, 0.2**0.8, 0.2**0.2])
    assert [factor(s) for s in (50, 65, 79, 500)] == pytest.approx([1.0, 0.1**0.5, 0.1, 0.1])
    assert decay_factor(59, 60, 0.1, "siamcar", steps_per_epoch=10) == 1.0  # no epoch after the 6th
    assert decay_factor(5, 7, 0.1, "siamcar", steps_per_epoch=2) == pytest.approx(0.2**0.6)  # E = 4
    with pytest.raises(ConfigError, match="needs steps_per_epoch"):
        decay_factor(0, 80, 0.1, "siamcar")
    cfg = OptimConfig(lr0=0.005, lrf=0.1, decay="siamcar")
    assert StepSchedule(cfg, 80, 0, steps_per_epoch=10).group_lr(65, 0.005, is_bias=False) == pytest.approx(
        0.005 * 0.1**0.5
    )


def test_schedule_values_at_known_steps():
    cfg = OptimConfig(lr0=0.01, lrf=0.01, momentum=0.937, warmup_bias_lr=0.1, warmup_momentum=0.8)
    sched = StepSchedule(cfg, total_steps=1000, warmup=100)
    lf50 = (1 - 0.05) * 0.99 + 0.01
    assert sched.group_lr(0, 0.01, is_bias=False) == 0.0
    assert sched.group_lr(0, 0.01, is_bias=True) == pytest.approx(0.1)
    assert sched.group_lr(50, 0.01, is_bias=False) == pytest.approx(0.5 * 0.01 * lf50)
    assert sched.group_lr(50, 0.01, is_bias=True) == pytest.approx(0.1 + 0.5 * (0.01 * lf50 - 0.1))
    assert sched.momentum(0) == pytest.approx(0.8) and sched.momentum(50) == pytest.approx(0.8685)
    lf100 = 0.9 * 0.99 + 0.01
    assert sched.group_lr(100, 0.01, is_bias=True) == pytest.approx(0.01 * lf100)
    assert sched.momentum(100) == 0.937
    assert sched.group_lr(1000, 0.01, is_bias=False) == pytest.approx(0.01 * 0.01)


def test_schedule_apply_sets_groups_and_momentum():
    model = _net()
    cfg = OptimConfig(lr0=0.01, weight_decay=5e-4)
    opt = build_optimizer(param_groups(model, cfg.weight_decay, cfg.lr0), cfg)
    assert isinstance(opt, torch.optim.SGD) and opt.defaults["nesterov"]
    kinds = {g["kind"]: g for g in opt.param_groups}
    assert set(kinds) == {"decay", "norm", "bias"}
    assert kinds["decay"]["weight_decay"] == 5e-4 and kinds["norm"]["weight_decay"] == 0.0
    assert kinds["bias"]["weight_decay"] == 0.0
    assert len(kinds["decay"]["params"]) == 2 and len(kinds["norm"]["params"]) == 1
    assert len(kinds["bias"]["params"]) == 2  # BN bias and conv bias
    StepSchedule(cfg, 200, 100).apply(opt, 0)
    assert kinds["decay"]["lr"] == 0.0 and kinds["bias"]["lr"] == pytest.approx(0.1)
    assert kinds["decay"]["momentum"] == pytest.approx(0.8)
    adam_cfg = OptimConfig(
        optimizer="adamw", lr0=1e-3, momentum=0.9, warmup_bias_lr=None, warmup_momentum=None
    )
    adam = build_optimizer(param_groups(model, 1e-4, 1e-3), adam_cfg)
    StepSchedule(adam_cfg, 100, 0).apply(adam, 50)
    for group in adam.param_groups:
        assert group["lr"] == pytest.approx(1e-3 * 0.505) and group["betas"] == (0.9, 0.999)
    classic = build_optimizer(param_groups(model, 1e-4, 1e-3), OptimConfig(optimizer="sgd_classic"))
    assert isinstance(classic, torch.optim.SGD) and not classic.defaults["nesterov"]


def test_param_groups_respect_include_and_requires_grad():
    model = _net()
    for name, param in model.named_parameters():
        param.requires_grad_(name.startswith("2."))
    groups = param_groups(model, 1e-4, 1e-3, tag="head_")
    names = {g["name"] for g in groups}
    assert names == {"head_decay", "head_bias"}
    assert sum(len(g["params"]) for g in groups) == 2
    assert param_groups(model, 1e-4, 1e-3, include=lambda n: False) == []
    with pytest.raises(ConfigError, match="no trainable"):
        build_optimizer([], OptimConfig())


def test_frozen_norm_layers_go_to_eval():
    model = _net().train()
    for param in model[1].parameters():
        param.requires_grad_(False)
    set_frozen_norm_eval(model)
    assert not model[1].training and model[0].training


def test_budget_and_warmup_resolution():
    assert resolve_steps(2, None, 10, "x") == 20
    assert resolve_steps(2, 7, 10, "x") == 7
    assert resolve_steps(0.25, None, 10, "x") == 2
    with pytest.raises(ConfigError, match="no batch"):
        resolve_steps(1, None, 0, "baseline")
    with pytest.raises(ConfigError, match="at least one step"):
        resolve_steps(0, None, 10, "baseline")
    cfg = OptimConfig(warmup_epochs=3.0, warmup_min_steps=100)
    assert warmup_steps(cfg, 10, 1000) == 100 and warmup_steps(cfg, 50, 1000) == 150
    with pytest.raises(ConfigError, match="does not fit"):
        warmup_steps(cfg, 10, 100)
    assert warmup_steps(OptimConfig(warmup_epochs=0, warmup_min_steps=0), 10, 5) == 0


def test_config_validation():
    with pytest.raises(ConfigError, match="optimizer"):
        OptimConfig(optimizer="rmsprop")
    with pytest.raises(ConfigError, match="decay"):
        OptimConfig(decay="step")
    with pytest.raises(ConfigError, match="lrf"):
        OptimConfig(lrf=0.0)
    with pytest.raises(ConfigError, match="EMA"):
        ModelEMA(_net(), decay=1.0)
