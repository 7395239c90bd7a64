"""The paper experiment end to end on the CPU, in-process through the console script.

``uavfuse run experiment=paper`` on a tiny dataset in the real benchmark's layout: a few sequences of the
paper synthetic preset (visible 1920×1080, infrared 640×512), six frames each, read as real data
(``dataset.generate`` stays false, the root is passed as ``data.root``). The command line changes only
budgets, input sizes, the seed list, the bench's batch, the device and the paths (:func:`overrides`;
the first test checks that nothing else moves), so a config error in the paper experiment fails the
suite instead of a cluster job hours later: its model, stage structure, precision, λ list, encodings,
methods and report all run here.
"""

import dataclasses
import json
import math
from pathlib import Path

import mlflow
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf
from study_factory import CONF, compose_study, config_leaves
from study_factory import run_cli as uavfuse

from uavfuse.config import ModelConfig
from uavfuse.data import AntiUAVDataset
from uavfuse.data.synth.config import as_synth_config
from uavfuse.detector import YOLOv5
from uavfuse.detector.precision import AMX_FLAG, AUTO, cpu_flags
from uavfuse.fusion.methods import METHODS
from uavfuse.records.schema import read_records

pytestmark = pytest.mark.slow

PAPER = OmegaConf.load(CONF / "experiment" / "paper.yaml")
STAGES = ("baseline", "gaussian", "evidential")
MODALITIES = ("infrared", "visible")
SEQUENCES = {"train": 2, "val": 1, "test": 1}
FRAMES = 6  # per sequence: the paper preset renders 1920×1080 visible frames
LAMBDA_METHODS = ("dbf", "dbf_doc")
DATA = "anti-uav-rgbt"  # the dataset root inside the test's folder
# Budgets: a few optimizer steps per stage instead of the study's epochs, the baseline's warm-up (3
# epochs, at least 100 steps) cut to fit them, batches of 2 frames (the baseline still accumulates 4);
# the gate 2 epochs instead of 20.
BUDGETS = {
    "train.baseline.epochs": "null",
    "train.baseline.max_steps": "3",
    "train.baseline.batch_size": "2",
    "train.baseline.optim.warmup_epochs": "0",
    "train.baseline.optim.warmup_min_steps": "1",
    "train.gaussian.head_epochs": "null",
    "train.gaussian.head_max_steps": "1",
    "train.gaussian.epochs": "null",
    "train.gaussian.max_steps": "1",
    "train.gaussian.batch_size": "2",
    "train.evidential.epochs": "null",
    "train.evidential.max_steps": "2",
    "train.evidential.batch_size": "2",
    "train.gate.epochs": "2",
}
STEPS = {"baseline": 3, "gaussian": 1 + 1, "evidential": 2}
SIZES = {"img_size.infrared": "[64,96]", "img_size.visible": "[64,96]"}  # network input [H, W]
SEEDS = {"seeds": "[0]"}
BENCH = {"bench.batch_size": "2", "bench.warmup": "0", "bench.repeats": "1"}
DEVICE = ["trainer=cpu"]  # the CPU trainer group instead of the GPU one
OPTIONS = {**BUDGETS, **SIZES, **SEEDS, **BENCH}


def overrides(data_root: Path, cache_dir: Path) -> list[str]:
    """The command line after ``experiment=paper``; besides the groups above only paths and loader
    plumbing: the dataset root, the frame cache inside the test's folder, no DataLoader workers."""
    paths = {"data.root": str(data_root), "data.cache_dir": str(cache_dir), "data.num_workers": "0"}
    return [*DEVICE, *(f"{k}={v}" for k, v in {**OPTIONS, **paths}.items())]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("paper")
    with pytest.MonkeyPatch.context() as mp_:
        mp_.setenv("UAVFUSE_ROOT", str(path))
        mp_.chdir(path)
        yield path


@pytest.fixture(scope="module")
def main_job(root):
    data = root / DATA
    splits = [f"synth.splits.{split}={n}" for split, n in SEQUENCES.items()]
    uavfuse("data", "synth", "synth=paper", f"out={data}", *splits, f"synth.n_frames=[{FRAMES},{FRAMES}]")
    uavfuse("run", "experiment=paper", *overrides(data, root / "frames"))
    return root


def test_the_command_line_changes_budgets_sizes_seeds_bench_device_and_paths_only(tmp_path):
    paper = compose_study(["experiment=paper", f"data.root={tmp_path}"])
    ours = compose_study(["experiment=paper", *overrides(tmp_path, tmp_path / "frames")])
    base = dict(config_leaves(OmegaConf.to_container(paper, resolve=True)))
    run = dict(config_leaves(OmegaConf.to_container(ours, resolve=True)))
    assert set(base) == set(run)
    changed = {key for key in base if base[key] != run[key]}
    allowed = {*OPTIONS, "data.cache_dir", "data.num_workers"}
    assert {k for k in changed if not k.startswith("trainer.")} <= allowed
    assert set(BUDGETS) <= changed and run["trainer.accelerator"] == "cpu" != base["trainer.accelerator"]
    # the structure under test is the paper experiment's own
    assert run["study"] == "paper" and run["dataset.generate"] is False
    assert run["model.name"] == "yolov5s" and run["train.baseline.accumulate"] == 4
    assert list(ours.eval.methods) == list(METHODS)
    assert list(ours.eval.lambdas) == list(PAPER.eval.lambdas) and len(ours.eval.lambdas) == 5
    assert list(ours.eval.encodings) == ["vacuous", "objectness"] == list(PAPER.eval.encodings)


def test_the_data_is_the_paper_preset_in_the_benchmark_layout(main_job):
    written = json.loads((main_job / DATA / "synth.json").read_text())["config"]
    sizes = {"splits": SEQUENCES, "n_frames": [FRAMES, FRAMES]}
    preset = as_synth_config(OmegaConf.merge(OmegaConf.load(CONF / "synth" / "paper.yaml"), sizes))
    assert written == dataclasses.asdict(preset)  # the paper preset, only fewer and shorter sequences
    assert (written["visible"]["width"], written["infrared"]["width"]) == (1920, 640)
    for split, n in SEQUENCES.items():
        sequences = AntiUAVDataset(main_job / DATA, split).sequences
        assert len(sequences) == n and {s.num_frames for s in sequences} == {FRAMES}, split


def job_config(root: Path):
    (path,) = root.glob("outputs/paper/*/.hydra/config.yaml")
    return OmegaConf.load(path)


def cpu_rule(setting: str) -> set[str]:
    """What train.precision becomes on this CPU: an explicit value as given; ``auto`` is fp32 without
    AMX bf16 tiles and, with them, whichever of bf16 and fp32 measured faster."""
    if setting != AUTO:
        return {setting}
    return {"32-true", "bf16-mixed"} if AMX_FLAG in cpu_flags() else {"32-true"}


def metas(root: Path, stage: str) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((root / "artifacts" / stage).glob("*/meta.json"))]


def test_every_stage_of_both_streams_trains_the_paper_network_at_the_cpu_precision(main_job):
    cfg = job_config(main_job)
    assert cfg.model.name == "yolov5s" and cfg.trainer.accelerator == "cpu"
    precisions = cpu_rule(cfg.train.precision)
    resolved = set()
    for stage in STAGES:
        found = {m["config"]["data"]["modality"]: m for m in metas(main_job, stage)}
        assert sorted(found) == sorted(MODALITIES), stage
        for modality, meta in found.items():
            config, result = meta["config"], meta["result"]
            assert config["seed"] == 0 and config["data"]["img_size"] == [64, 96]
            assert (
                config["model"]["name"] == "yolov5s"
                and config["train"]["accumulate"] == cfg.train[stage].accumulate
            )
            model = result["model"]
            assert (model["depth_multiple"], model["width_multiple"]) == (
                ModelConfig.depth_multiple,
                ModelConfig.width_multiple,
            )
            assert result["global_step"] == result["total_steps"] == STEPS[stage], (stage, modality)
            assert (main_job / "artifacts" / stage / meta["key"] / "weights.pt").is_file()
            assert config["precision"] == result["precision"] and result["precision"] in precisions
            resolved.add(result["precision"])
    assert len(resolved) == 1  # one decision per process, shared by every stage
    client = MlflowClient(f"sqlite:///{main_job}/mlflow.db")
    experiment = client.get_experiment_by_name("paper").experiment_id
    train = client.search_runs([experiment], "tags.kind = 'train'")
    detector = [r for r in train if r.data.tags["stage"] in STAGES]
    assert len(detector) == len(STAGES) * len(MODALITIES)
    assert {r.data.tags["precision"] for r in detector} == resolved
    gates = {m["config"]["encoding"] for m in metas(main_job, "gate")}
    assert gates == set(PAPER.eval.encodings)  # `gated` is evaluated under both encodings


def test_records_of_every_split_for_both_streams(main_job):
    evidential = {m["config"]["data"]["modality"]: m["key"] for m in metas(main_job, "evidential")}
    records = metas(main_job, "records")
    assert sorted((m["config"]["split"], m["config"]["modality"]) for m in records) == sorted(
        (s, m) for s in SEQUENCES for m in MODALITIES
    )
    for meta in records:
        split, modality = meta["config"]["split"], meta["config"]["modality"]
        assert meta["upstream"] == {"weights": evidential[modality]}
        frames = read_records(main_job / "artifacts" / "records" / meta["key"])
        assert len(frames) == meta["result"]["frames"] == SEQUENCES[split] * FRAMES, (split, modality)


def expected_cells() -> set[tuple[str, float, str]]:
    """(method, λ, encoding) of every evaluation the paper experiment declares: λ swept for DBF and
    DBF-doc only, the other methods at λ = 1."""
    return {
        (method, float(lam), encoding)
        for method in METHODS
        for lam in (PAPER.eval.lambdas if method in LAMBDA_METHODS else [1.0])
        for encoding in PAPER.eval.encodings
    }


def test_an_evaluation_run_for_every_method_lambda_and_encoding(main_job):
    mlflow.set_tracking_uri(f"sqlite:///{main_job}/mlflow.db")
    found = mlflow.search_runs(experiment_names=["paper"])
    evals = found[found["tags.kind"] == "eval"]
    cells = list(
        zip(evals["tags.fusion"], evals["tags.lambda"].astype(float), evals["tags.encoding"], strict=True)
    )
    assert len(cells) == len(set(cells)) == 2 * (6 + 2 * 5)
    assert set(cells) == expected_cells()
    assert set(evals["status"]) == {"FINISHED"} and set(evals["tags.seed"]) == {"0"}
    assert set(evals["tags.theta_cls"]) == {"auto"}
    for column in ("metrics.val/acc", "metrics.test/acc", "metrics.test/ap50"):
        assert evals[column].map(math.isfinite).all(), column
    (parent,) = found.loc[found["tags.kind"] == "study", "run_id"]
    assert set(evals["tags.mlflow.parentRunId"]) == {parent}
    client = MlflowClient(f"sqlite:///{main_job}/mlflow.db")
    run = client.get_run(evals["run_id"].iloc[0])
    inputs = {d.dataset.name for d in run.inputs.dataset_inputs}
    assert {f"records/{s}/{m}" for s in ("val", "test") for m in MODALITIES} <= inputs
    assert (found["tags.kind"] == "bench").sum() == 1


def test_the_paper_report_has_every_table_and_no_missing_run(main_job):
    report = main_job / "reports" / "paper"
    tables = ("tab1_detection", "tab2_conflict", "tab3_presence", "tab4_theta_sweep", "tab5_failure_auroc",
              "tab6_attributes", "tab7_efficiency", "tab8_sigma2_size")  # fmt: skip
    for key in (*tables, "lambda_sweep", "encoding_comparison"):
        for ext in ("csv", "md", "tex"):
            assert (report / "tables" / f"{key}.{ext}").is_file(), (key, ext)
    for name in ("report.md", "vs_study.md", "vs_study.csv", "superseded_runs.csv"):
        assert (report / name).is_file(), name
    assert "synthetic stand-in" in (report / "vs_study.md").read_text().splitlines()[0]
    assert any((report / "figures").glob("*.png"))
    assert pd.read_csv(report / "missing_runs.csv").empty
    detection = pd.read_csv(report / "tables" / "tab1_detection.csv").query("source == 'measured'")
    assert set(zip(detection["split"], detection["method"], strict=True)) == {
        (s, m) for s in ("val", "test") for m in METHODS
    }
    sweep = pd.read_csv(report / "tables" / "lambda_sweep.csv")
    assert set(sweep["method"]) == set(LAMBDA_METHODS) and sorted(set(sweep["lambda"])) == list(
        PAPER.eval.lambdas
    )
    encodings = pd.read_csv(report / "tables" / "encoding_comparison.csv")
    assert set(encodings["encoding"]) == set(PAPER.eval.encodings)


def test_the_efficiency_table_times_the_trained_paper_networks(main_job):
    table = pd.read_csv(main_job / "reports" / "paper" / "tables" / "tab7_efficiency.csv")
    value = table.pivot_table(index="method", columns="metric", values="value")
    assert sorted(value.index) == sorted(METHODS)
    assert (value["fps_latency"] > 0).all() and (value["fps_throughput"] > 0).all()
    (meta,) = [m for m in metas(main_job, "evidential") if m["config"]["data"]["modality"] == "infrared"]
    params = sum(p.numel() for p in YOLOv5(**meta["result"]["model"]).parameters())
    assert value.at["ir", "params"] == value.at["rgb", "params"] == params
    assert value.at["dbf", "params"] == 2 * params
    assert set(table["input_hw"].dropna()) == {"IR 64x96, RGB 64x96"}
    assert set(table["device"].dropna()) == {"cpu"}
