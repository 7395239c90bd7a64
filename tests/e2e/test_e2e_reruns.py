"""End to end through the console script, in-process: reruns of the smoke study's main job reuse what
they can (artifacts, evaluation runs) and redo exactly what a changed setting or code version asks for.

The tests work in order on one copy of the session's shared smoke study (``smoke_study``).
"""

import json

import pandas as pd
import pytest
from smoke_study import all_runs, artifact_dirs, runs
from study_factory import run_cli as uavfuse

pytestmark = pytest.mark.slow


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
