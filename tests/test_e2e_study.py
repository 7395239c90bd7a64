"""End to end through the console script, in-process: the main job and the sweep on the smoke study.

One tiny synthetic split and one artifact store are shared by every test here, so training happens once
(in the main job) and the sweeps that follow must reuse it.
"""

import json
import multiprocessing as mp
import shutil
import subprocess
import sys

import mlflow
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient
from study_factory import run_cli as uavfuse

from uavfuse.evaluation import Evaluation
from uavfuse.fusion.methods import Method, apply_method
from uavfuse.records.paired import pair_records
from uavfuse.records.schema import read_records
from uavfuse.workflow.artifacts import ArtifactStore
from uavfuse.workflow.mlflow_runs import ensure_experiment, log_evaluation
from uavfuse.workflow.trained import MANIFESTS, TrainedSeed

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("study")
    with pytest.MonkeyPatch.context() as mp_:
        mp_.setenv("UAVFUSE_ROOT", str(path))
        mp_.chdir(path)
        yield path


def runs(root, study, kind="eval"):
    uri = f"sqlite:///{root}/mlflow.db"
    mlflow.set_tracking_uri(uri)
    return mlflow.search_runs(experiment_names=[study], filter_string=f"tags.kind = '{kind}'")


def artifact_paths(root):
    """Every artifact folder (the trained studies' manifests are not artifacts)."""
    return [p for p in (root / "artifacts").glob("*/*") if p.is_dir() and p.parent.name != MANIFESTS]


def artifact_dirs(root):
    return sorted(p.name for p in artifact_paths(root))


def new_stages(root, before):
    """The stages of the artifacts not among ``before`` (folder names)."""
    return {p.parent.name for p in artifact_paths(root) if p.name not in before}


@pytest.fixture(scope="module")
def main_job(root):
    uavfuse("run", "experiment=smoke")
    return root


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


def all_runs(root, study="smoke"):
    client = MlflowClient(f"sqlite:///{root}/mlflow.db")
    experiment = client.get_experiment_by_name(study).experiment_id
    return client, client.search_runs([experiment], max_results=1000)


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


def test_a_rerun_with_nothing_to_do_adds_no_run_and_changes_no_artifact(main_job, capsys):
    before, (_, runs_before) = artifact_dirs(main_job), all_runs(main_job)
    capsys.readouterr()
    uavfuse("run", "experiment=smoke")
    _, runs_after = all_runs(main_job)
    assert artifact_dirs(main_job) == before
    assert sorted(r.info.run_id for r in runs_after) == sorted(r.info.run_id for r in runs_before)
    summary = [line for line in capsys.readouterr().out.splitlines() if "evaluations" in line]
    assert summary == [f"[seed {s}] evaluations  0 run, 8 already in MLflow (skipped)" for s in (0, 1)]


def test_rerunning_the_main_job_trains_and_counts_nothing_twice(main_job):
    before = artifact_dirs(main_job)
    uavfuse("run", "experiment=smoke", "bench.enabled=false")
    assert artifact_dirs(main_job) == before
    assert len(runs(main_job, "smoke")) == 2 * 8


def caption_variant(root, study="smoke") -> str:
    text = (root / "reports" / study / "tables" / "tab1_detection.md").read_text()
    return text.split("Acc variant: ", 1)[1].split(".", 1)[0]


def test_a_changed_evaluation_setting_re_evaluates_and_the_report_follows(main_job):
    before = artifact_dirs(main_job)
    uavfuse("run", "experiment=smoke", "eval.acc_variant=edtc", "bench.enabled=false")
    evals = runs(main_job, "smoke")
    assert len(evals) == 2 * 2 * 8 and artifact_dirs(main_job) == before  # re-evaluated, not retrained
    assert set(evals["params.eval.acc_variant"]) == {"antiuav", "edtc"}
    assert caption_variant(main_job) == "edtc"
    superseded = pd.read_csv(main_job / "reports" / "smoke" / "superseded_runs.csv")
    assert len(superseded) == 16 and set(superseded["changed"]) == {"eval.acc_variant: antiuav → edtc"}
    # asking for the antiuav evaluations again reuses their runs, and the report shows them again
    uavfuse("run", "experiment=smoke", "bench.enabled=false")
    assert len(runs(main_job, "smoke")) == 32 and caption_variant(main_job) == "antiuav"


def test_new_evaluation_code_re_evaluates(main_job, monkeypatch):
    import uavfuse.workflow.evaluations as study

    monkeypatch.setattr(study, "code_version", lambda: "touched")
    uavfuse("run", "experiment=smoke", "eval.methods=[abf]", "bench.enabled=false", "report.enabled=false")
    touched = runs(main_job, "smoke").query("`tags.code_version` == 'touched'")
    assert len(touched) == 2 and set(touched["params.eval.code_version"]) == {"touched"}


def test_the_gate_is_trained_per_encoding(main_job):
    gates = lambda: sorted((main_job / "artifacts" / "gate").glob("*/meta.json"))  # noqa: E731
    before = gates()
    uavfuse(
        "run", "experiment=smoke", "eval.methods=[gated]", "eval.encodings=[objectness]",
        "bench.enabled=false", "report.enabled=false",
    )  # fmt: skip
    new = [p for p in gates() if p not in before]
    assert len(new) == 2 and {json.loads(p.read_text())["config"]["encoding"] for p in new} == {"objectness"}
    objectness = runs(main_job, "smoke").query("`tags.encoding` == 'objectness'")
    assert len(objectness) == 2 and set(objectness["tags.fusion"]) == {"gated"}


def test_smoke_sweep_children_mean_std_and_idempotent_rerun(main_job):
    before = artifact_dirs(main_job)
    uavfuse(
        "-m", "experiment=smoke", "study=smoke_sweep", "stream_workers=1"
    )  # streams in process, as a one-GPU job runs them
    evals = runs(main_job, "smoke_sweep")
    # abf does not depend on λ: its two λ jobs per seed are one configuration
    assert len(evals) == 2 * 1 + 2 * 2
    parents = runs(main_job, "smoke_sweep", "study")
    assert len(parents) == 1 and set(evals["tags.mlflow.parentRunId"]) == {parents["run_id"][0]}
    assert artifact_dirs(main_job) == before, "the sweep must reuse the main job's training"
    table = pd.read_csv(main_job / "reports" / "smoke_sweep" / "tables" / "lambda_sweep.csv")
    assert len(table) > 0
    uavfuse("-m", "experiment=smoke", "study=smoke_sweep", "phase=eval")
    assert len(runs(main_job, "smoke_sweep")) == len(evals)
    assert artifact_dirs(main_job) == before


def test_failed_job_is_reported_missing(main_job):
    # seed 0's training is the main job's (reused); seed 7 was never trained, so its evaluation job fails
    uavfuse("train", "experiment=smoke", "study=smoke_fail", "seeds=[0]", "eval.methods=[abf]")
    with pytest.raises(SystemExit):
        uavfuse(
            "-m", "experiment=smoke", "study=smoke_fail", "phase=eval", "seeds=[0],[7]", "eval.methods=[abf]"
        )
    uavfuse("report", "experiment=smoke", "study=smoke_fail", "seeds=[0,7]", "eval.methods=[abf]")
    missing = pd.read_csv(main_job / "reports" / "smoke_fail" / "missing_runs.csv")
    assert missing["seed"].astype(int).tolist() == [7]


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


ROBUSTNESS = (
    "run",
    "experiment=smoke",
    "task=robustness",
    "degrade=[infrared,both]",
    "degrade.severities=[4]",
    "robustness.encodings=[vacuous]",
    "robustness.frame_stride=2",
)


def test_the_robustness_study_reuses_the_main_job_and_writes_its_report(main_job, capsys):
    trained = set(artifact_dirs(main_job))
    uavfuse(*ROBUSTNESS)
    built = set(artifact_dirs(main_job))
    stages = new_stages(main_job, trained)
    assert stages == {"records"}  # the corrupted streams' records; nothing trained
    out = main_job / "reports" / "robustness"
    tidy = pd.read_csv(out / "tables" / "robustness.csv")
    assert list(tidy.columns) == [
        "corruption",
        "modality",
        "severity",
        "split",
        "method",
        "encoding",
        "lambda",
        "metric",
        "mean",
        "std",
        "n",
    ]
    assert set(zip(tidy.modality, tidy.corruption, strict=True)) == {
        ("infrared", n) for n in ("crossover", "noise", "blur", "decoys", "dropout")
    } | {("both", "offset"), ("both", "dropout")}
    assert set(tidy.severity) == {0, 4} and set(tidy.split) == {"test"} and set(tidy.n) <= {0, 2}
    assert (tidy[tidy.metric == "acc"].n == 2).all()  # C p99 is undefined where no pair ever detects
    assert {"acc", "ap50", "ece", "conflict_p99", "u_fused_median"} <= set(tidy.metric)
    assert set(tidy[tidy.method == "dbf"]["lambda"]) == {0.25, 1.0, 4.0}
    # an infrared corruption leaves the RGB stream's own metrics exactly as clean
    rgb = tidy[(tidy.method == "rgb") & (tidy.modality == "infrared")].set_index(
        ["corruption", "metric", "severity"]
    )
    clean, corrupted = rgb.xs(0, level="severity")["mean"], rgb.xs(4, level="severity")["mean"]
    pd.testing.assert_series_equal(clean, corrupted, check_exact=True, check_names=False)
    # severity 0 is the same clean records under every corruption: its rows agree across corruptions
    cell = ["method", "encoding", "lambda", "metric"]
    per_corruption = [
        rows.set_index(cell)["mean"].sort_index()
        for _, rows in tidy[tidy.severity == 0].groupby(["modality", "corruption"])
    ]
    for rows in per_corruption[1:]:
        pd.testing.assert_series_equal(rows, per_corruption[0])
    paired = pd.read_csv(out / "tables" / "paired_differences.csv")
    assert set(paired.comparison) == {"dbf_minus_abf", "dbf_doc_minus_abf"} and "sign_agree" in paired
    views = pd.read_csv(out / "tables" / "n_views.csv")
    assert set(views.views) == {"2 streams", "3 views (+visible_haze)"} and set(views.method) == {
        "abf",
        "dbf_doc",
    }
    for name in ("robustness", "paired_differences", "n_views"):
        assert (out / "tables" / f"{name}.md").is_file() and (out / "tables" / f"{name}.tex").is_file()
    assert sorted(p.name for p in (out / "figures").glob("*.png")) == [
        "acc_severity_vacuous.png",
        "conflict_distribution_vacuous.png",
        "u_fused_right_wrong.png",
    ]
    findings = (out / "findings.md").read_text()
    assert "## DBF and DBF-doc against ABF" in findings and "## N views" in findings
    assert len(runs(main_job, "smoke", "robustness")) == 1
    # a rerun computes nothing again
    capsys.readouterr()
    uavfuse(*ROBUSTNESS)
    assert "records     starts" not in capsys.readouterr().out and set(artifact_dirs(main_job)) == built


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


def dbf_cell(root):
    """The smoke study's evaluation runs of detect's default: dbf, seed 0, λ 1, vacuous, θ auto."""
    evaluated = runs(root, "smoke")
    return evaluated[
        (evaluated["tags.fusion"] == "dbf")
        & (evaluated["tags.seed"] == "0")
        & (evaluated["tags.lambda"] == "1.0")
        & (evaluated["tags.encoding"] == "vacuous")
        & (evaluated["tags.theta_cls"] == "auto")
    ]


def test_detect_on_a_test_sequence_decides_what_the_evaluation_decided(main_job, capsys):
    trained = TrainedSeed.open(main_job / "artifacts", "smoke", 0)
    tables = {m: read_records(trained.records("test", m).path) for m in ("infrared", "visible")}
    sequence = sorted(tables["infrared"]["sequence"].unique())[0]
    folder = main_job / "data" / "synth" / "tiny" / "test" / sequence
    out = main_job / "detect"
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
    folder = sorted((main_job / "data" / "synth" / "tiny" / "test").iterdir())[0]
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
    folder = sorted((main_job / "data" / "synth" / "tiny" / "test").iterdir())[0]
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


@pytest.fixture(scope="module")
def detect_track_job(main_job):
    """The smoke detect-track study on the main job: (root, artifact folders before it)."""
    trained = set(artifact_dirs(main_job))
    uavfuse("run", "experiment=smoke", "task=detect_track")
    return main_job, trained


def test_the_detect_track_study_trains_trackers_once_and_writes_its_report(detect_track_job, capsys):
    main_job, trained = detect_track_job
    built = set(artifact_dirs(main_job))
    stages = new_stages(main_job, trained)
    assert stages == {"records", *(f"tracker_{s}" for s in ("siamcar", "gaussian", "evidential", "verify"))}
    out = main_job / "reports" / "detect_track"
    tidy = pd.read_csv(out / "tables" / "detect_track.csv")
    assert list(tidy.columns) == ["configuration", "data", "method", "split", "metric", "mean", "std", "n"]
    assert set(tidy.configuration) == {"detect", "detect_track_peak", "detect_track_verify"}
    assert set(tidy.data) == {"default", "reappearance"} and set(tidy.method) == {"ir", "rgb", "dbf"}
    assert set(tidy.metric) == {"acc", "miou", "track_share", "switches_per_100"} and set(tidy.n) == {2}
    for ext in ("md", "tex"):
        assert (out / "tables" / f"detect_track.{ext}").is_file()
    assert len(list((out / "figures").glob("signals_*.png"))) == 6
    assert "## Which explanation the numbers support" in (out / "findings.md").read_text()
    # detect-only on the study's own data is the main study's decision: its test Acc, seed for seed
    evals = runs(main_job, "smoke")
    main_acc = evals[evals["tags.encoding"] == "vacuous"].groupby("tags.fusion")["metrics.test/acc"].mean()
    detect = tidy[(tidy.configuration == "detect") & (tidy.data == "default") & (tidy.metric == "acc")]
    detect = detect[detect.split == "test"].set_index("method")["mean"]
    pd.testing.assert_series_equal(
        detect.sort_index(), main_acc[detect.index].sort_index(), check_names=False
    )
    assert len(runs(main_job, "smoke", "detect_track")) == 1
    capsys.readouterr()
    uavfuse("run", "experiment=smoke", "task=detect_track")  # a rerun trains nothing
    assert "tracker siamcar  starts" not in capsys.readouterr().out and set(artifact_dirs(main_job)) == built


def test_detect_with_tracking_runs_the_detect_track_studys_trackers_and_thresholds(
    detect_track_job, tmp_path
):
    main_job, _ = detect_track_job
    folder = sorted((main_job / "data" / "synth" / "tiny" / "test").iterdir())[0]
    built = set(artifact_dirs(main_job))
    uavfuse(
        "detect", f"sequence={folder}", "study=smoke", "tracking=verify", "video=false", f"out={tmp_path}"
    )
    rows = [json.loads(line) for line in (tmp_path / "frames.jsonl").read_text().splitlines()]
    assert rows and {r["state"] for r in rows} <= {"DETECT", "TRACK"}
    assert set(artifact_dirs(main_job)) == built  # the study's trackers, nothing trained


# Runs `uavfuse detect` twice in one fresh process (without and with tracking) where importing Lightning or
# MLflow fails: the command must need neither.
WITHOUT_TRAINING_FRAMEWORK = """
import importlib.abc, sys

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("lightning", "mlflow"):
            raise ImportError(f"uavfuse detect imported {name}")

sys.meta_path.insert(0, Refuse())
from uavfuse.cli import main

out, *args = sys.argv[1:]
for tracking in ([], ["tracking=peak"]):
    sys.argv = ["uavfuse", "detect", *args, *tracking, f"out={out}/{len(tracking)}"]
    main()
"""


def test_detect_with_and_without_tracking_imports_no_training_framework(detect_track_job, tmp_path):
    main_job, _ = detect_track_job
    folder = sorted((main_job / "data" / "synth" / "tiny" / "test").iterdir())[0]
    args = [f"sequence={folder}", "study=smoke", "video=false", "device=cpu"]
    done = subprocess.run(
        [sys.executable, "-c", WITHOUT_TRAINING_FRAMEWORK, str(tmp_path), *args],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    plain, tracked = (json.loads((tmp_path / str(n) / "summary.json").read_text()) for n in (0, 1))
    assert plain["tracking"] is None and plain["theta_source"].startswith("mlflow run ")
    assert tracked["tracking"] == "peak" and "thresholds" in tracked


def test_the_detect_track_study_runs_siamcars_architecture_from_a_local_checkpoint(
    main_job, tmp_path, monkeypatch, capsys
):
    import torch

    from uavfuse.tracker.model import siamcar_tracker
    from uavfuse.workflow import networks

    # SiamCAR's strides and geometry at tiny widths: a full ResNet-50 would take minutes per frame here
    tiny = {"width": 8, "blocks": (1, 1, 1, 1), "adjusted": 32}
    monkeypatch.setattr(
        networks, "siamcar_tracker", lambda activation, **heads: siamcar_tracker(activation, **tiny, **heads)
    )
    body = {
        k: v + 0.01 if v.is_floating_point() else v
        for k, v in siamcar_tracker(**tiny).backbone.body.state_dict().items()
    }
    checkpoint = tmp_path / "resnet50.model"
    torch.save(body, checkpoint)
    before = set(artifact_dirs(main_job))
    args = ["experiment=smoke", "task=detect_track", "seeds=[0]", "detect_track.data=[default]",
            "detect_track.methods=[ir]", "detect_track.configurations=[detect,detect_track_verify]",
            f"detect_track.checkpoint={checkpoint}", f"detect_track.out={tmp_path / 'report'}"]  # fmt: skip
    uavfuse("run", *args, "detect_track.backbone=resnet50")
    assert "trackers (resnet50)" in capsys.readouterr().out
    store = ArtifactStore(main_job / "artifacts")
    new = [p for p in (main_job / "artifacts").glob("tracker_*/*") if p.is_dir() and p.name not in before]
    assert len(new) == 4 * 2  # four stages per stream
    first = next(p for p in new if p.parent.name == "tracker_siamcar")
    artifact = store.find("tracker_siamcar", first.name)
    assert artifact.meta["result"]["tracker"]["backbone"] == "resnet50"
    weights = torch.load(first / "weights.pt", weights_only=True)
    loaded = weights["backbone.body.conv1.weight"]
    torch.testing.assert_close(loaded, body["conv1.weight"])  # loaded, then kept frozen
    tidy = pd.read_csv(tmp_path / "report" / "tables" / "detect_track.csv")
    assert set(tidy.configuration) == {"detect", "detect_track_verify"} and set(tidy.method) == {"ir"}
    assert set(tidy.n) == {1}
    with pytest.raises(SystemExit):
        uavfuse("run", *args, "detect_track.backbone=detector")
    assert "detect_track.checkpoint holds SiamCAR's weights" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        uavfuse(
            "run", *args, "detect_track.backbone=resnet50", f"detect_track.checkpoint={tmp_path / 'no.pth'}"
        )
    assert f"detect_track.checkpoint: {tmp_path / 'no.pth'}: no such file" in capsys.readouterr().err
