"""End to end through the console script, in-process: what the smoke study's main job leaves, read by
``uavfuse detect``, and MLflow under parallel jobs.

The main job is the session's shared smoke study (``smoke_study``): trained once, read here, changed
nowhere.
"""

import json
import multiprocessing as mp
import shutil

import pandas as pd
import pytest
from mlflow.tracking import MlflowClient
from smoke_study import all_runs, dbf_cell, first_test_sequence, in_study, runs, shared_smoke_study
from study_factory import run_cli as uavfuse

from uavfuse.evaluation import Evaluation
from uavfuse.fusion.methods import Method, apply_method
from uavfuse.records.paired import pair_records
from uavfuse.records.schema import read_records
from uavfuse.workflow.mlflow_runs import ensure_experiment, log_evaluation
from uavfuse.workflow.trained import TrainedSeed

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    """The shared smoke study (read only: the tests here change nothing in it)."""
    with in_study(shared_smoke_study(tmp_path_factory)) as root:
        yield root


def test_main_job_writes_every_table_and_figure(main_job, capsys):
    report = main_job / "reports" / "smoke"
    for key in (
        "tab1_detection",
        "tab2_conflict",
        "tab3_presence",
        "tab4_theta_sweep",
        "tab5_failure_auroc",
        "tab6_attributes",
        "tab7_efficiency",
        "tab8_sigma2_size",
    ):
        for ext in ("csv", "md", "tex"):
            assert (report / "tables" / f"{key}.{ext}").is_file(), (key, ext)
    for name in ("report.md", "vs_study.md", "vs_study.csv", "superseded_runs.csv", "missing_runs.csv"):
        assert (report / name).is_file(), name
    assert "synthetic stand-in" in (report / "vs_study.md").read_text().splitlines()[0]
    assert any((report / "figures").glob("*.png"))
    detection = pd.read_csv(report / "tables" / "tab1_detection.csv")
    assert len(detection) > 0
    evals = runs(main_job, "smoke")
    assert len(evals) == 2 * 8 and set(evals["status"]) == {"FINISHED"}
    assert len(runs(main_job, "smoke", "bench")) == 1
    parents = runs(main_job, "smoke", "study")
    assert len(parents) == 1 and set(evals["tags.mlflow.parentRunId"]) == {parents["run_id"][0]}


def test_the_mlflow_tree_a_researcher_browses(main_job):
    client, found = all_runs(main_job)
    by_kind = {}
    for run in found:
        by_kind.setdefault(run.data.tags.get("kind"), []).append(run)
    assert set(by_kind) == {"study", "train", "eval", "bench"} and len(by_kind["study"]) == 1
    parent = by_kind["study"][0].info.run_id
    children = [r for r in found if r.info.run_id != parent]
    assert {r.data.tags.get("mlflow.parentRunId") for r in children} == {parent}
    train = by_kind["train"]
    assert len(train) == 2 * 2 * 3 + 2  # seeds x modalities x stages, plus one gate per seed
    for run in train:
        assert {"stage", "seed", "git_sha", "artifact_key"} <= set(run.data.tags)
        assert run.data.tags["stage"] == "gate" or run.data.tags["modality"] in ("infrared", "visible")
    names = [r.info.run_name for r in by_kind["eval"]]
    assert len(set(names)) == len(names) == 2 * 8
    baseline = next(r for r in train if r.data.tags["stage"] == "baseline")
    curve = client.get_metric_history(baseline.info.run_id, "train/loss")
    assert len(curve) > 1 and min(m.timestamp for m in curve) > 1_700_000_000_000  # real ms, per step
    run = client.get_run(by_kind["eval"][0].info.run_id)
    assert min(m.timestamp for m in client.get_metric_history(run.info.run_id, "val/acc")) > 0
    inputs = {d.dataset.name for d in run.inputs.dataset_inputs}
    assert inputs == {f"records/{s}/{m}" for s in ("val", "test") for m in ("infrared", "visible")}
    figures = {f.path for f in client.list_artifacts(run.info.run_id, "figures")}
    # the tiny split rarely has two emitted present frames: then there is no sparsification curve to draw
    assert "figures/reliability_val.png" in figures
    assert figures <= {"figures/reliability_val.png", "figures/sparsification_test.png"}


def _log_one(uri, experiment_id, seed):
    evaluation = Evaluation(metrics={"test/acc": 0.5 + seed / 10})
    tags = {"seed": str(seed), "fusion": "abf", "lambda": "1.0", "theta_cls": "auto", "encoding": "vacuous"}
    log_evaluation(uri, experiment_id, evaluation, tags=tags, params={"seed": seed})


def test_four_parallel_jobs_lose_no_run(tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    experiment_id = ensure_experiment(uri, "parallel", tmp_path / "mlartifacts")
    procs = [mp.get_context("spawn").Process(target=_log_one, args=(uri, experiment_id, s)) for s in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(900)  # bounds a hang only: four spawned processes import MLflow, slow on a loaded machine
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    logged = MlflowClient(uri).search_runs([experiment_id])
    assert sorted(int(r.data.tags["seed"]) for r in logged) == [0, 1, 2, 3]


def test_the_robustness_study_without_a_main_job_says_to_run_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("UAVFUSE_ROOT", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    uavfuse("data", "synth", "synth=tiny", f"out={tmp_path}/data/synth/tiny")
    with pytest.raises(SystemExit) as exit_info:
        uavfuse("run", "experiment=smoke", "task=robustness", "degrade=[visible]")
    assert exit_info.value.code == 1
    error = capsys.readouterr().err
    assert "study smoke, seed 0: its trained streams not in " in error and "; make run" in error
    assert not (tmp_path / "artifacts").exists() or not any((tmp_path / "artifacts").glob("*/*"))


def test_detect_on_a_test_sequence_decides_what_the_evaluation_decided(main_job, capsys, tmp_path):
    trained = TrainedSeed.open(main_job / "artifacts", "smoke", 0)
    tables = {m: read_records(trained.records("test", m).path) for m in ("infrared", "visible")}
    sequence = sorted(tables["infrared"]["sequence"].unique())[0]
    folder = main_job / "data" / "synth" / "tiny" / "test" / sequence
    out = tmp_path / "detect"
    capsys.readouterr()
    uavfuse("detect", f"sequence={folder}", "study=smoke", "seed=0", f"out={out}")
    console = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["annotated.mp4", "frames.jsonl", "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    cell = dbf_cell(main_job)
    assert summary["theta_source"] in {f"mlflow run {r}" for r in cell["run_id"]}
    assert summary["theta_cls"] == cell["metrics.val/theta_cls"].iloc[0]
    assert f"Acc {summary['acc']:.3f}" in console and summary["method"] == "dbf"
    # on the frames the study recorded, detect's decisions are the evaluation's (the records ran in batches
    # of trainer.infer_batch_size, detect at batch 1: float32 kernels may differ in the last bits)
    paired = pair_records({m: t[t["sequence"] == sequence] for m, t in tables.items()})
    decided = apply_method(Method("dbf"), paired)
    rows = {r["frame"]: r for r in map(json.loads, (out / "frames.jsonl").read_text().splitlines())}
    assert len(rows) == summary["frames"] >= paired.num_frames
    assert [rows[t]["emitted"] for t in paired.frame] == decided.emitted(summary["theta_cls"]).tolist()
    assert [rows[t]["u"] for t in paired.frame] == pytest.approx(decided.uncertainty.tolist(), abs=1e-4)


def test_a_copied_study_opens_elsewhere_whatever_the_code_version_precision_and_device(
    main_job, tmp_path, monkeypatch
):
    copy, elsewhere = tmp_path / "copy", tmp_path / "elsewhere"
    shutil.copytree(main_job / "artifacts", copy / "artifacts")
    shutil.copy(main_job / "mlflow.db", copy / "mlflow.db")
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    monkeypatch.delenv("UAVFUSE_ROOT")
    folder = first_test_sequence(main_job)
    cell = dbf_cell(main_job)

    def detect(out, *overrides):
        study_overrides = ",".join(f'"{o}"' for o in (f"paths.root={copy}", *overrides))
        args = ("detect", f"sequence={folder}", "study=smoke", "device=cpu", "theta_cls=auto", "video=false")
        uavfuse(*args, f"out={out}", f"study_overrides=[{study_overrides}]")
        rows = map(json.loads, (out / "frames.jsonl").read_text().splitlines())
        decided = [(r["frame"], r["emitted"], r["u"]) for r in rows]
        return json.loads((out / "summary.json").read_text()), decided

    summary, decided = detect(tmp_path / "copied")
    how = TrainedSeed.open(copy / "artifacts", "smoke", 0).trained("visible")
    assert how["accelerator"] == "cpu" and how["git_sha"] not in ("", "unknown")
    assert summary["theta_cls"] == cell["metrics.val/theta_cls"].iloc[0]
    assert all(path.startswith(str(copy)) for path in summary["weights"].values())
    # a later code version, another precision answer and a GPU-trained study's accelerator change nothing
    monkeypatch.setattr("uavfuse.workflow.evaluations.code_version", lambda: "edited")
    monkeypatch.setattr(
        "uavfuse.workflow.training.train_precision", lambda *a, **k: pytest.fail("recomputed")
    )
    again, decided_again = detect(tmp_path / "again", "trainer.accelerator=gpu", "train.precision=bf16-mixed")
    assert again["theta_cls"] == summary["theta_cls"] and again["weights"] == summary["weights"]
    assert decided_again == decided


def test_detect_runs_one_stream_from_weight_files_and_refuses_bad_input(main_job, capsys, tmp_path):
    folder = first_test_sequence(main_job)
    weights = TrainedSeed.open(main_job / "artifacts", "smoke", 0).detector("infrared")
    out = tmp_path / "ir"
    uavfuse(
        "detect",
        f"infrared={folder / 'infrared.mp4'}",
        "study=smoke",
        f"weights.infrared={weights.path / 'weights.pt'}",
        "theta_cls=0.5",
        "video=false",
        f"out={out}",
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "ir" and summary["acc"] is None and summary["theta_source"] == "given"
    assert sorted(p.name for p in out.iterdir()) == ["frames.jsonl", "summary.json"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        uavfuse("detect", f"visible={tmp_path / 'missing.mp4'}", "study=smoke", f"out={tmp_path / 'no'}")
    assert exit_info.value.code == 1
    assert "missing.mp4: video file does not exist" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()
