"""The trained smoke study that the end-to-end test files share, and readers of it (no tests here).

``uavfuse run experiment=smoke`` trains it once per test session. pytest-xdist runs each file in a
worker process of its own, so the first file that asks builds it, under a file lock, in the session's
temporary folder; the others wait for it and then read it. A file whose tests change the study (reruns,
sweeps, the robustness and detect-track studies) works on its own copy (:func:`smoke_study_copy`),
which reuses every artifact and MLflow run: a copied study opens in place.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import mlflow
import pytest
from mlflow.tracking import MlflowClient
from study_factory import run_cli

from uavfuse.workflow.trained import MANIFESTS

BUILT = "built"  # written inside the study once its main job finished


def shared_smoke_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The smoke study's root, its main job run once per session (whichever worker asks first)."""
    base = tmp_path_factory.getbasetemp()
    session = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # shared by the workers
    root = session / "smoke-study"
    with open(session / "smoke-study.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / BUILT).exists():
            root.mkdir(exist_ok=True)
            with in_study(root):
                run_cli("run", "experiment=smoke")
            (root / BUILT).touch()
    return root


def smoke_study_copy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the shared smoke study (its root), for tests that change it."""
    copy = tmp_path_factory.mktemp("study") / "smoke"
    shutil.copytree(shared_smoke_study(tmp_path_factory), copy)
    return copy


@contextlib.contextmanager
def in_study(root: Path) -> Iterator[Path]:
    """A context in which the console script works on the study at ``root`` (its root and cwd)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("UAVFUSE_ROOT", str(root))
        patch.chdir(root)
        yield root


def runs(root: Path, study: str, kind: str = "eval"):
    """The study's MLflow runs of ``kind`` as a DataFrame."""
    mlflow.set_tracking_uri(f"sqlite:///{root}/mlflow.db")
    return mlflow.search_runs(experiment_names=[study], filter_string=f"tags.kind = '{kind}'")


def all_runs(root: Path, study: str = "smoke"):
    """(client, every run of the study)."""
    client = MlflowClient(f"sqlite:///{root}/mlflow.db")
    experiment = client.get_experiment_by_name(study).experiment_id
    return client, client.search_runs([experiment], max_results=1000)


def artifact_paths(root: Path) -> list[Path]:
    """Every artifact folder (the trained studies' manifests are not artifacts)."""
    return [p for p in (root / "artifacts").glob("*/*") if p.is_dir() and p.parent.name != MANIFESTS]


def artifact_dirs(root: Path) -> list[str]:
    return sorted(p.name for p in artifact_paths(root))


def new_stages(root: Path, before) -> set[str]:
    """The stages of the artifacts not among ``before`` (folder names)."""
    return {p.parent.name for p in artifact_paths(root) if p.name not in before}


def first_test_sequence(root: Path) -> Path:
    """The smoke split's first test sequence."""
    return sorted((root / "data" / "synth" / "tiny" / "test").iterdir())[0]


def dbf_cell(root: Path):
    """The smoke study's evaluation runs of detect's default: dbf, seed 0, λ 1, vacuous, θ auto."""
    evaluated = runs(root, "smoke")
    return evaluated[
        (evaluated["tags.fusion"] == "dbf")
        & (evaluated["tags.seed"] == "0")
        & (evaluated["tags.lambda"] == "1.0")
        & (evaluated["tags.encoding"] == "vacuous")
        & (evaluated["tags.theta_cls"] == "auto")
    ]
