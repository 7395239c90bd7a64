"""A new sqlite tracking database is a copy of a migrated empty one: the same as MLflow's own, at once."""

from __future__ import annotations

import sqlite3

from mlflow.tracking import MlflowClient

from uavfuse.workflow import mlflow_db
from uavfuse.workflow.mlflow_db import prepare_database
from uavfuse.workflow.mlflow_runs import ensure_experiment


def schema(path) -> tuple:
    """(each table's columns: name, type, not null, primary key; the migration version; the experiments)
    of a tracking database."""
    with sqlite3.connect(path) as db:
        names = [row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        tables = {
            name: sorted(tuple(col[1:4]) + (col[5],) for col in db.execute(f'PRAGMA table_info("{name}")'))
            for name in sorted(names)
        }
        version = db.execute("SELECT version_num FROM alembic_version").fetchall()
        experiments = db.execute("SELECT experiment_id, name, artifact_location FROM experiments").fetchall()
    db.close()
    return tables, version, experiments


def test_a_new_database_is_the_one_mlflow_creates_and_takes_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    by_mlflow, copied = tmp_path / "mlflow.db", tmp_path / "study" / "mlflow.db"
    MlflowClient(f"sqlite:///{by_mlflow}").search_experiments()
    prepare_database(f"sqlite:///{copied}")
    assert schema(copied) == schema(by_mlflow)  # Default's artifact location included: <cwd>/mlruns/0
    assert [p.name for p in copied.parent.iterdir()] == ["mlflow.db"]  # no temporary copy left
    uri = f"sqlite:///{copied}"
    experiment = ensure_experiment(uri, "study", tmp_path / "mlartifacts")
    client = MlflowClient(uri)
    run = client.create_run(experiment).info.run_id
    client.log_metric(run, "test/acc", 0.5)
    client.set_terminated(run)
    assert client.get_run(run).data.metrics == {"test/acc": 0.5}


def test_an_existing_database_and_other_stores_are_left_alone(tmp_path):
    existing = tmp_path / "mlflow.db"
    existing.write_bytes(b"not touched")
    prepare_database(f"sqlite:///{existing}")
    assert existing.read_bytes() == b"not touched"
    prepare_database("http://127.0.0.1:5000")
    prepare_database(f"postgresql://user@localhost/{tmp_path.name}")
    assert list(tmp_path.iterdir()) == [existing]


def test_a_database_that_appears_meanwhile_is_kept(tmp_path, monkeypatch):
    target = tmp_path / "mlflow.db"
    template = tmp_path / "template.db"  # stands in for the migrated one: an empty experiments table
    with sqlite3.connect(template) as db:
        db.execute("CREATE TABLE experiments (experiment_id INTEGER, name TEXT, artifact_location TEXT)")
    db.close()

    def concurrent_job_first(src, dst):
        target.write_bytes(b"the other job's")
        return original(src, dst)

    original = mlflow_db.shutil.copyfile
    monkeypatch.setattr(mlflow_db.shutil, "copyfile", concurrent_job_first)
    mlflow_db._copy_new(template, target)
    assert target.read_bytes() == b"the other job's"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mlflow.db", "template.db"]


def test_an_unwritable_cache_leaves_the_creation_to_mlflow(tmp_path, monkeypatch):
    blocked = tmp_path / "cache-is-a-file"
    blocked.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocked))
    target = tmp_path / "study" / "mlflow.db"
    prepare_database(f"sqlite:///{target}")
    assert not target.exists()
    experiment = ensure_experiment(f"sqlite:///{target}", "study")
    assert MlflowClient(f"sqlite:///{target}").get_experiment(experiment).name == "study"
