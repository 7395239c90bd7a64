"""End to end through the console script, in-process: Hydra multiruns of the smoke study reuse the main
job's training, report mean ± std over their jobs, and list a failed job's run as missing.

On a copy of the session's shared smoke study (``smoke_study``).
"""

import pandas as pd
import pytest
from smoke_study import artifact_dirs, runs
from study_factory import run_cli as uavfuse

pytestmark = pytest.mark.slow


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
