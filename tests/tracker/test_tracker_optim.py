"""The tracker stages' optimiser and learning rates (``TrackerStageConfig.optim``, an ``OptimConfig``):
the recipe the stages trained with before they took the detector stages' config, step for step.

Expected values were recorded from the stages as they were then: ``torch.optim.SGD`` (classical momentum
0.9, weight decay 1e-4 on every parameter) or ``Adam`` (betas 0.9 / 0.999); the learning rate stepped per
optimizer step ``k`` by ``LambdaLR`` over SiamCAR's epoch factor (warm-up ``0.2 ** (1 - e / 5)`` for
epochs ``e < 5``, then ``0.1 ** ((e - 5) / (E - 6))`` over ``E`` epochs) or a constant 1, or by
``CosineAnnealingLR(T_max=T, eta_min=lr / 100)``: ``eta_min + (lr - eta_min) (1 + cos(pi k / T)) / 2``.
SiamCAR's and the constant schedule repeat those floating-point operations, so they match bit for bit;
torch's cosine updates recursively, the closed form now used agrees to about 1e-15.
"""

import copy

import pytest
import torch
from study_factory import compose_study

from uavfuse.errors import ConfigError
from uavfuse.stages.common import OptimConfig
from uavfuse.stages.tracker import TrackerStage, TrackerStageConfig
from uavfuse.studies.detect_track.trackers import stage_config
from uavfuse.tracker.model import siamcar_tracker

COSINE = 1e-12  # relative tolerance against torch's recursive cosine


def _stage(cfg: TrackerStageConfig) -> tuple[TrackerStage, torch.optim.Optimizer]:
    net = siamcar_tracker(
        width=8, blocks=(1, 1, 1, 1), adjusted=32, gaussian=True, evidential=True, verification=True
    )
    stage = TrackerStage(net, cfg)
    return stage, stage.configure_optimizers()


def _lrs(cfg: TrackerStageConfig, steps: list[int]) -> list[list[float]]:
    """Every group's learning rate at each optimizer step of ``steps``, as the stage sets it."""
    stage, optimizer = _stage(cfg)
    out = []
    for step in steps:
        stage.schedule.apply(optimizer, step)
        out.append([group["lr"] for group in optimizer.param_groups])
    return out


@pytest.fixture(scope="module")
def paper():
    return compose_study(["experiment=detect_track_paper"]).detect_track


@pytest.fixture(scope="module")
def demo():
    return compose_study(["experiment=detect_track"]).detect_track


def test_the_appendix_siamcar_stage_keeps_siamcars_schedule(paper):
    cfg = stage_config(paper, "siamcar")  # 20 epochs of 20000 / 80 = 250 steps; layers 2-4 at 0.1x
    assert (cfg.steps_per_epoch, cfg.total_steps) == (250, 5000)
    steps = [0, 249, 250, 1249, 1250, 3000, 4999]
    assert _lrs(cfg, steps) == [
        [0.001, 0.0001],  # 0.005 * 0.2 ** (1 - 0 / 5): epoch 0 (and the backbone's 0.0005 * the same)
        [0.001, 0.0001],  # epoch 0's last step
        [0.001379729661461215, 0.00013797296614612148],  # 0.005 * 0.2 ** (1 - 1 / 5): epoch 1
        [0.0036238983183884783, 0.0003623898318388478],  # 0.005 * 0.2 ** (1 - 4 / 5): epoch 4's last
        [0.005, 0.0005],  # epoch 5: 0.005 * 0.1 ** 0
        [0.0015811388300841897, 0.00015811388300841897],  # 0.005 * 0.1 ** ((12 - 5) / (20 - 6)): epoch 12
        [0.0005, 5e-05],  # 0.005 * 0.1 ** (14 / 14): epoch 19, the last
    ]


def test_the_appendix_constant_and_cosine_stages(paper):
    gaussian = stage_config(paper, "gaussian")  # 30 epochs x 250 steps at lr 1e-4
    assert _lrs(gaussian, [0, 3777, 7499]) == [[1e-4]] * 3
    evidential = stage_config(paper, "evidential")  # T = 40 x 250 = 10000 steps, lr 1e-4, eta_min 1e-6
    assert evidential.total_steps == 10_000
    expected = [
        1e-4,  # k = 0
        8.550178566873408e-05,  # k = 2500: 1e-6 + 99e-6 * (1 + cos(pi / 4)) / 2
        5.0500000000000435e-05,  # k = 5000: 1e-6 + 99e-6 / 2
        1.0000024427270672e-06,  # k = 9999: 1e-6 + 99e-6 * (1 + cos(pi * 9999 / 10000)) / 2
    ]
    got = [lrs[0] for lrs in _lrs(evidential, [0, 2500, 5000, 9999])]
    assert got == pytest.approx(expected, rel=COSINE)


def test_the_demo_stages_anneal_to_one_percent(demo):
    siamcar = stage_config(demo, "siamcar")  # 200 steps from lr 0.01, eta_min 1e-4
    expected = [
        0.01,  # k = 0
        0.008550178566873413,  # k = 50: 1e-4 + 0.0099 * (1 + cos(pi / 4)) / 2
        0.0050500000000000015,  # k = 100: 1e-4 + 0.0099 / 2
        0.0015498214331265913,  # k = 150: 1e-4 + 0.0099 * (1 + cos(3 pi / 4)) / 2
        0.0001006106692157801,  # k = 199: 1e-4 + 0.0099 * (1 + cos(pi * 199 / 200)) / 2
    ]
    assert [lrs[0] for lrs in _lrs(siamcar, [0, 50, 100, 150, 199])] == pytest.approx(expected, rel=COSINE)
    gaussian = stage_config(demo, "gaussian")  # 60 steps from lr 1e-3
    expected = [1e-3, 0.0005050000000000002, 1.0678380296485954e-05]  # k = 0, 30, 59 (as above, T = 60)
    assert [lrs[0] for lrs in _lrs(gaussian, [0, 30, 59])] == pytest.approx(expected, rel=COSINE)
    verify = stage_config(demo, "verify")  # Adam, 100 steps from lr 0.01
    expected = [0.01, 0.008550178566873411, 0.005050000000000002, 0.00010244252618962859]  # k = 0, 25, 50, 99
    assert [lrs[0] for lrs in _lrs(verify, [0, 25, 50, 99])] == pytest.approx(expected, rel=COSINE)


def test_the_optimisers_are_sgd_with_classical_momentum_and_adam(paper, demo):
    for cfg in (stage_config(paper, "siamcar"), stage_config(demo, "gaussian")):
        _, optimizer = _stage(cfg)
        assert type(optimizer) is torch.optim.SGD
        for group in optimizer.param_groups:
            assert (group["momentum"], group["nesterov"], group["dampening"]) == (0.9, False, 0)
            assert group["weight_decay"] == 1e-4  # every parameter, biases and norms too
    _, adam = _stage(stage_config(demo, "verify"))
    assert type(adam) is torch.optim.Adam
    assert [(g["betas"], g["weight_decay"], g["eps"]) for g in adam.param_groups] == [
        ((0.9, 0.999), 1e-4, 1e-8)
    ]


def test_epoch_lengths_and_clear_errors():
    cfg = TrackerStageConfig(epochs=20, pairs_per_epoch=1000, batch_size=80)
    assert cfg.steps_per_epoch == 13 and cfg.total_steps == 260
    assert TrackerStageConfig(max_steps=7).total_steps == 7
    with pytest.raises(ConfigError, match="epochs and pairs_per_epoch go together"):
        TrackerStageConfig(epochs=3)
    with pytest.raises(ConfigError, match="optim.decay=siamcar and backbone_from_epoch count in epochs"):
        TrackerStageConfig(optim=OptimConfig(decay="siamcar"))
    with pytest.raises(ConfigError, match="decay must be one of"):
        OptimConfig(decay="step")


def test_a_wrong_stage_setting_names_its_key(demo):
    bad = copy.deepcopy(demo)
    bad.siamcar.optim.decay = "step"
    with pytest.raises(ConfigError, match=r"detect_track\.siamcar: decay must be one of"):
        stage_config(bad, "siamcar")
    bad = copy.deepcopy(demo)
    bad.verify.optim.lr0 = 0.0
    with pytest.raises(ConfigError, match=r"detect_track\.verify: need lr0 > 0"):
        stage_config(bad, "verify")
