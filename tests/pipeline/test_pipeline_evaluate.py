"""evaluate_method on hand-made records, and its MLflow child run with identity-based skipping."""

import numpy as np
import pytest
from mlflow.tracking import MlflowClient
from test_pipeline_methods import GT, SHIFT, make_records

from uavfuse.errors import ConfigError
from uavfuse.pipeline.evaluate import evaluate_method
from uavfuse.pipeline.paired import pair_records
from uavfuse.pipeline.tracking import (
    end_run,
    ensure_experiment,
    finished_run,
    log_evaluation,
    run_identity,
    start_run,
)


def _split(seq):
    ir = make_records(
        [(GT, (GT, 0.9, 0.0, 0.02, 0.9)), (GT, (SHIFT, 0.6, 0.1, 0.05, 0.8)), (None, None), (GT, None)], seq
    )
    rgb = make_records(
        [(GT, (SHIFT, 0.8, 0.1, 0.04, 0.9)), (GT, (GT, 0.7, 0.0, 0.01, 0.9)), (None, None), (GT, None)], seq
    )
    return pair_records({"infrared": ir, "visible": rgb})


@pytest.fixture(scope="module")
def splits():
    return {"val": _split("a"), "test": _split("b")}


def test_evaluate_method_calibrates_on_val_and_reports_every_split(splits):
    ev = evaluate_method(splits, "dbf")
    assert ev.metrics["val/theta_cls"] == ev.metrics["test/theta_cls"]
    # frame 3 is present but neither stream detects: one miss of three present frames
    expected_acc = (1 + 1 + 1 + 0) / 4 - 0.2 * (1 / 3) ** 0.3
    assert ev.metrics["test/acc"] == pytest.approx(expected_acc)
    assert ev.metrics["test/share_both"] == pytest.approx(0.5)
    assert ev.metrics["test/share_neither"] == pytest.approx(0.5)
    assert {"curves/theta_sweep_val", "curves/sparsification_test", "curves/reliability_val"} <= set(
        ev.tables
    )
    assert not ev.has_attributes


def test_single_stream_evaluation_has_size_tables(splits):
    ev = evaluate_method(splits, "ir", theta=0.5)
    assert "tables/sigma2_size_test" in ev.tables and "curves/sigma2_val" in ev.tables
    assert "curves/theta_sweep_val" not in ev.tables
    with pytest.raises(ConfigError, match="theta_cls"):
        evaluate_method(splits, "ir", theta=1.5)
    with pytest.raises(ConfigError, match="val"):
        evaluate_method({"test": splits["test"]}, "ir")


def test_evaluation_run_is_logged_and_identity_found(splits, tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    exp = ensure_experiment(uri, "unit", tmp_path / "mlartifacts")
    assert ensure_experiment(uri, "unit") == exp
    parent = start_run(uri, exp, "study", {"kind": "study"})
    tags = {"seed": "0", "fusion": "abf", "lambda": "1.0", "theta_cls": "auto", "encoding": "vacuous"}
    tags["identity"] = run_identity("unit", tags, {"val/infrared": "k1"})
    assert finished_run(uri, exp, tags["identity"]) is None
    run_id = log_evaluation(
        uri,
        exp,
        evaluate_method(splits, "abf"),
        tags=tags,
        params={"eval": {"x": [1, 2]}},
        parent_run_id=parent,
    )
    end_run(uri, parent)
    assert finished_run(uri, exp, tags["identity"]) == run_id
    run = MlflowClient(uri).get_run(run_id)
    assert run.data.tags["kind"] == "eval" and run.data.tags["mlflow.parentRunId"] == parent
    assert run.data.tags["attributes"] == "missing"
    assert np.isfinite(run.data.metrics["test/acc"]) and run.data.params["eval.x"] == "[1, 2]"
    files = {f.path for f in MlflowClient(uri).list_artifacts(run_id, "curves")}
    assert "curves/sparsification_test.csv" in files
    other = run_identity("unit", tags, {"val/infrared": "k2"})
    assert other != tags["identity"]
