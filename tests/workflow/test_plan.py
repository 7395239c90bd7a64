"""The dry run of ``make sweep`` (``uavfuse plan``): jobs of both phases, launcher, training budget and
hours, checked against numbers worked out by hand from the config; nothing is trained, launched or
written."""

from __future__ import annotations

import sys

import pytest
import torch
from split_factory import write_tiny_split
from study_factory import compose_study

from uavfuse import cli
from uavfuse.data.datamodule import shard_size
from uavfuse.errors import DatasetError
from uavfuse.stages.common import steps_per_epoch
from uavfuse.workflow import throughput
from uavfuse.workflow.plan import sweep_plan

PINS = ["eval.methods=[dms]", "eval.lambdas=[1.0]", "eval.encodings=[vacuous]", "eval.theta_cls=auto"]
PIN_LIST = "plan.train_pins=[" + ",".join(f'"{p}"' for p in PINS) + "]"
RATE = 0.1  # images per second: the hours below are easy to check

# The paper experiment on the tiny split (train: 2 sequences of 16 frames), with small batches so that
# every budget rule shows: frame stride 2 -> 16 training frames (visible: at most 5 of the 8 strided
# frames per sequence -> 10).
OVERRIDES = [
    "experiment=paper",
    "hydra/launcher=snellius",
    "data.frame_stride=2",
    "train.baseline.batch_size=2",  # x 4 accumulated (the study's)
    "train.gaussian.batch_size=4",
    "train.evidential.max_steps=7",
    "train.gate.record_stride=2",
    "train.gate.batch_size=3",
    "+stream_overrides.visible.data.max_frames_per_sequence=5",
    "+stream_overrides.visible.train.baseline.max_steps=11",
    f"plan.images_per_s={RATE}",
    PIN_LIST,
]
# (stage, stream): (samples per epoch, steps per epoch, steps, batch, accumulate), by hand:
EXPECTED = {
    # 16 frames / batch 2 = 8 batches / 4 accumulated = 2 steps per epoch x 20 epochs
    ("baseline", "infrared"): (16, 2, 40, 2, 4),
    # 16 / 4 = 4 steps per epoch: 5 head epochs, 25 fine-tune epochs
    ("gaussian head", "infrared"): (16, 4, 20, 4, 1),
    ("gaussian fine-tune", "infrared"): (16, 4, 100, 4, 1),
    # max_steps wins over epochs; 16 / 64 -> 1 step per epoch
    ("evidential", "infrared"): (16, 1, 7, 64, 1),
    # 10 frames / 2 = 5 batches / 4 -> 2 steps per epoch; max_steps 11 (the stream override)
    ("baseline", "visible"): (10, 2, 11, 2, 4),
    ("gaussian head", "visible"): (10, 3, 15, 4, 1),
    ("gaussian fine-tune", "visible"): (10, 3, 75, 4, 1),
    ("evidential", "visible"): (10, 1, 7, 64, 1),
    # records every 2 x 2 = 4th frame: 2 x 4 = 8; 8 / 3 -> 3 steps per epoch x 20 epochs
    ("gate vacuous", "both"): (8, 3, 60, 3, 1),
    ("gate objectness", "both"): (8, 3, 60, 3, 1),
}


def compose_plan(overrides):
    return compose_study(overrides, hydra=True)


@pytest.fixture(scope="module")
def tiny_split(tmp_path_factory):
    return write_tiny_split(tmp_path_factory.mktemp("tiny") / "data")


@pytest.fixture
def study_root(tmp_path, monkeypatch):
    """An empty ``paths.root``: whatever a run would write (artifacts, mlflow.db, multirun/) goes here."""
    root = tmp_path / "study"
    root.mkdir()
    monkeypatch.setenv("UAVFUSE_ROOT", str(root))
    return root


def no_measurement(*args, **kwargs):
    raise AssertionError("a given plan.images_per_s must not be measured")


def test_paper_plan_counts_jobs_steps_images_and_hours(tiny_split, study_root, monkeypatch):
    monkeypatch.setattr(throughput, "phase_images_per_s", no_measurement)
    plan = sweep_plan(compose_plan([*OVERRIDES, f"data.root={tiny_split}"]))

    train, evaluate = plan.phases
    assert [job["seeds"] for job in train.jobs] == [[0], [1], [2]]  # one training job per seed
    assert train.varying == ["seeds"] and tuple(train.pins) == tuple(PINS)
    assert len(evaluate.jobs) == 3 * 8  # seed x method, as hydra.sweeper.params define
    assert evaluate.varying == ["seeds", "eval.methods"]
    # per seed: 6 methods x 2 encodings, dbf and dbf_doc x 5 lambdas x 2 encodings
    assert plan.evaluations == plan.report_cells == 3 * (6 * 2 + 2 * 5 * 2)
    assert plan.seeds == 3

    got = {
        (p.label, p.stream): (p.samples, p.steps_per_epoch, p.steps, p.batch, p.accumulate)
        for p in plan.budget.phases
    }
    assert got == EXPECTED
    images = {key: steps * batch * acc for key, (_, _, steps, batch, acc) in EXPECTED.items()}
    assert {(p.label, p.stream): p.images for p in plan.budget.phases} == images
    assert images[("baseline", "infrared")] == 320 and images[("gate vacuous", "both")] == 180

    detector_images = sum(n for (label, _), n in images.items() if not label.startswith("gate"))
    assert detector_images == 320 + 80 + 400 + 448 + 88 + 60 + 300 + 448
    assert plan.hours_per_seed == pytest.approx(detector_images / RATE / 3600)
    assert plan.hours(plan.budget.phases[0]) == pytest.approx(320 / RATE / 3600)
    assert plan.hours(plan.budget.phases[-1]) is None  # the gate: no image rate applies

    text = plan.render()
    assert "dry run" in text.splitlines()[0]
    assert "partition gpu_a100, 1 GPU, 18 CPUs, 120 GB and 720 min per job" in text
    assert f"{RATE:g} (given: plan.images_per_s)" in text
    assert "training only" in text
    assert f"{plan.hours_per_seed:.2f} h" in text and f"{3 * plan.hours_per_seed:.2f} h" in text
    assert f"one training job: {plan.hours_per_seed:.2f} h of training, fits timeout_min=720 (12.0 h)" in text
    assert "Traceback" not in text

    assert list(study_root.iterdir()) == []  # no artifacts, MLflow database or sweep folder


def test_ddp_ranks_share_each_epoch(tiny_split, study_root, monkeypatch):
    monkeypatch.setattr(throughput, "phase_images_per_s", no_measurement)
    one = sweep_plan(compose_plan([*OVERRIDES, f"data.root={tiny_split}"]))
    two = sweep_plan(
        compose_plan([*OVERRIDES, f"data.root={tiny_split}", "trainer=ddp", "trainer.devices=2"])
    )
    for a, b in zip(one.budget.phases, two.budget.phases, strict=True):
        if a.stage == "gate":
            continue
        assert b.devices == 2 and b.samples == a.samples
        assert b.steps_per_epoch == steps_per_epoch(shard_size(a.samples, 2), a.batch, a.accumulate)
        assert b.images == b.steps * b.batch * b.accumulate * 2
    assert "of training on 2 GPUs" in two.render()


def test_the_budget_table_is_aligned(tiny_split, study_root, monkeypatch):
    monkeypatch.setattr(throughput, "phase_images_per_s", no_measurement)
    lines = sweep_plan(compose_plan([*OVERRIDES, f"data.root={tiny_split}"])).render().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("training budget")) + 1
    table = lines[start : start + 1 + len(EXPECTED) + 1]  # header, phases, total
    assert table[0].split()[:3] == ["stage", "stream", "samples/epoch"]
    assert table[-1].split()[0] == "total"
    ends = {len(line) for line in table[:-1]}
    assert len(ends) == 1  # every row as wide as the header: right-aligned numbers end together


def test_a_missing_real_dataset_is_a_clear_error_naming_data_root(tmp_path, study_root):
    missing = tmp_path / "no-such-data"
    with pytest.raises(DatasetError, match=rf"data\.root={missing}: no usable train split.*Anti-UAV"):
        sweep_plan(compose_plan([*OVERRIDES, f"data.root={missing}"]))


def test_a_generated_dataset_is_planned_from_the_generator_without_writing_it(
    tmp_path, study_root, monkeypatch
):
    monkeypatch.setattr(throughput, "phase_images_per_s", no_measurement)
    root = tmp_path / "synth"
    plan = sweep_plan(
        compose_plan(["experiment=smoke", f"data.root={root}", "plan.images_per_s=50", PIN_LIST])
    )
    assert "to be generated" in plan.budget.data
    baseline = plan.budget.phases[0]
    # synth=tiny: 2 train sequences of 12 frames; train=smoke: 8 steps of 8
    assert (baseline.samples, baseline.steps, baseline.images) == (24, 8, 64)
    assert [job["seeds"] for job in plan.phases[0].jobs] == [[0], [1]]
    assert len(plan.phases[1].jobs) == 2 * 2 * 2  # experiment smoke: seeds x methods x lambdas
    assert "Hydra's basic launcher" in plan.launcher.description
    assert not root.exists() and list(study_root.iterdir()) == []


@pytest.fixture
def one_thread():
    """One torch thread: tiny convolutions on a busy 2-core machine time far more steadily."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_without_a_figure_the_rate_is_measured_here(tmp_path, study_root, one_thread):
    """A few real training steps per phase (the smoke network at 64x96, one stream, fp32)."""
    cfg = compose_plan(
        [
            "experiment=smoke",
            f"data.root={tmp_path / 'synth'}",
            "modalities=[infrared]",
            "train.precision=32-true",
            "plan.measure_batch=1",
            "plan.measure_steps=1",
        ]
    )
    plan = sweep_plan(cfg)
    detector = [p for p in plan.budget.phases if p.stage != "gate"]
    assert [p.label for p in detector] == ["baseline", "gaussian head", "gaussian fine-tune", "evidential"]
    assert set(plan.rates.per_phase) == {("infrared", p.label) for p in detector}
    assert all(rate > 0 for rate in plan.rates.per_phase.values())
    assert "measured here per phase on cpu, batch 1, 1 timed steps" in plan.rates.source
    assert "precision 32-true" in plan.rates.source
    text = plan.render()
    assert "hours on this machine" in text
    assert "8 jobs, evaluation axes pinned (none: plan.train_pins is empty)" in text  # smoke: 2 x 2 x 2
    assert list(study_root.iterdir()) == []


def test_the_command_prints_the_plan_or_one_error_line(tiny_split, tmp_path, study_root, monkeypatch, capsys):
    """``uavfuse plan`` as ``make sweep DRY=1`` calls it: the plan on stdout, no run folder or log file in
    the start directory; a missing dataset is one error line and exit status 1."""
    monkeypatch.setattr(throughput, "phase_images_per_s", no_measurement)
    start = tmp_path / "start"
    start.mkdir()
    monkeypatch.chdir(start)
    monkeypatch.setattr(sys, "argv", ["uavfuse", "plan", *OVERRIDES, f"data.root={tiny_split}"])
    cli.main()
    out = capsys.readouterr().out
    assert out.startswith("sweep plan of experiment=paper")
    assert "phase 1, train (`uavfuse train -m phase=train`): 3 jobs" in out
    assert "phase 2, evaluate (`uavfuse run -m phase=eval`): 24 jobs, 96 evaluations" in out

    monkeypatch.setattr(sys, "argv", ["uavfuse", "plan", *OVERRIDES, f"data.root={tmp_path / 'none'}"])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    assert exit_info.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uavfuse: error: data.root=")
    assert list(study_root.iterdir()) == [] and list(start.iterdir()) == []
