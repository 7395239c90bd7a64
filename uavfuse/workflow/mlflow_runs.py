"""MLflow bookkeeping of a study: the experiment, its parent run, and one child run per evaluation.

Always an explicit tracking URI (default ``sqlite:///<cwd>/mlflow.db``); the client API is used
throughout (no process-global active run), so parallel jobs can log into one database. A run's
*identity* (:func:`run_identity`) hashes everything that can change its numbers: the experiment, the
seed, the full evaluation settings, the input artifact keys and the evaluation code's version.
:func:`finished_run` finds an earlier FINISHED run with the same identity so a repeated job is
skipped rather than counted twice; :func:`mark_requested` then stamps that run's ``requested_at``
tag, so the report, which takes each table cell's most recently requested run, shows it again.
Schema of evaluation runs (the report's contract): tags ``kind=eval``, ``seed``, ``fusion``,
``lambda``, ``theta_cls``, ``encoding`` (the table cell), ``acc_variant``, ``dataset``
(synthetic | real), ``experiment``, ``git_sha``, ``code_version``, ``identity``, ``requested_at``
(ms since the epoch); params ``eval.*`` (the full evaluation settings) and ``inputs.*``; metrics
``<split>/<name>``; CSV artifacts ``curves/…`` and ``tables/…``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import subprocess
import tempfile
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mlflow
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from mlflow.entities import Dataset, DatasetInput, InputTag, Metric, Param, RunStatus
from mlflow.tracking import MlflowClient
from mlflow.utils.mlflow_tags import MLFLOW_DATASET_CONTEXT, MLFLOW_PARENT_RUN_ID, MLFLOW_RUN_NAME
from omegaconf import DictConfig

from uavfuse.evaluation import Evaluation
from uavfuse.report import figures as report_figures
from uavfuse.workflow.artifacts import Artifact
from uavfuse.workflow.mlflow_db import prepare_database

if TYPE_CHECKING:  # an annotation only
    from uavfuse.bench import BenchResult

REQUESTED_AT = "requested_at"
PACKAGE_DIR = Path(__file__).resolve().parents[1]
_BATCH = 100
PARENT_FILE = "mlflow_parent_run_id"


def default_tracking_uri(root: str | Path | None = None) -> str:
    """``sqlite:///<root or cwd>/mlflow.db`` as an absolute path."""
    return f"sqlite:///{(Path(root) if root else Path.cwd()).resolve() / 'mlflow.db'}"


@functools.cache
def git_sha() -> str:
    """The commit of the checkout this package runs from (``unknown`` outside a git checkout), looked up
    once per process and whatever the working directory."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=PACKAGE_DIR, capture_output=True, text=True
        )
    except OSError:
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 else "unknown"


def ensure_experiment(tracking_uri: str, name: str, artifact_location: str | Path | None = None) -> str:
    """Create (or find) the experiment and its database; returns the experiment id. Call once before
    parallel jobs start so they never race to create the schema (a new sqlite database is a copy of a
    migrated one, :func:`~uavfuse.workflow.mlflow_db.prepare_database`)."""
    prepare_database(tracking_uri)
    client = MlflowClient(tracking_uri)
    found = client.get_experiment_by_name(name)
    if found is not None:
        return found.experiment_id
    location = Path(artifact_location).resolve().as_uri() if artifact_location else None
    try:
        return client.create_experiment(name, artifact_location=location)
    except mlflow.exceptions.MlflowException:  # created meanwhile by another process
        return client.get_experiment_by_name(name).experiment_id


def run_identity(
    experiment: str, seed: int, settings: Mapping[str, Any], inputs: Mapping[str, str], code_version: str
) -> str:
    """Hash of the experiment, the seed, the full evaluation ``settings``, the artifact keys the run is
    computed from (records, gate) and the evaluation code's version: a changed setting, a retrained
    upstream or edited evaluation code gives a new identity, a repeated job does not."""
    payload = {
        "experiment": experiment,
        "seed": int(seed),
        "settings": dict(settings),
        "inputs": dict(inputs),
        "code_version": code_version,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def now_ms() -> int:
    return int(time.time() * 1000)


def mark_requested(tracking_uri: str, run_id: str) -> None:
    """Stamp ``requested_at`` = now on a run a job asked for again (see module docs)."""
    MlflowClient(tracking_uri).set_tag(run_id, REQUESTED_AT, str(now_ms()))


def start_run(
    tracking_uri: str,
    experiment_id: str,
    name: str,
    tags: Mapping[str, Any],
    parent_run_id: str | None = None,
) -> str:
    """Create a run (a child of ``parent_run_id`` when given) and return its id."""
    all_tags = {MLFLOW_RUN_NAME: name, **{k: str(v) for k, v in tags.items()}}
    if parent_run_id:
        all_tags[MLFLOW_PARENT_RUN_ID] = parent_run_id
    return MlflowClient(tracking_uri).create_run(experiment_id, tags=all_tags, run_name=name).info.run_id


def finished_run(tracking_uri: str, experiment_id: str, identity: str) -> str | None:
    """The newest FINISHED run with this identity tag, or None."""
    runs = MlflowClient(tracking_uri).search_runs(
        [experiment_id],
        filter_string=f"tags.identity = '{identity}' and attributes.status = 'FINISHED'",
        order_by=["attributes.start_time DESC"],
        max_results=1,
    )
    return runs[0].info.run_id if runs else None


def _flatten(prefix: str, value: Any) -> dict[str, str]:
    if isinstance(value, Mapping):
        out: dict[str, str] = {}
        for key, sub in value.items():
            out.update(_flatten(f"{prefix}.{key}" if prefix else str(key), sub))
        return out
    return {prefix: json.dumps(value) if isinstance(value, list | tuple) else str(value)}


def log_params(tracking_uri: str, run_id: str, params: Mapping[str, Any]) -> None:
    """Log a nested config as flat ``a.b.c`` params (values cut to MLflow's 6000-character limit)."""
    flat = [Param(k[:250], v[:6000]) for k, v in _flatten("", params).items()]
    client = MlflowClient(tracking_uri)
    for i in range(0, len(flat), _BATCH):
        client.log_batch(run_id, params=flat[i : i + _BATCH])


def log_metrics(tracking_uri: str, run_id: str, metrics: Mapping[str, float], step: int = 0) -> None:
    client = MlflowClient(tracking_uri)
    stamp = now_ms()
    entries = [Metric(k, float(v), stamp, step) for k, v in metrics.items()]
    for i in range(0, len(entries), 1000):
        client.log_batch(run_id, metrics=entries[i : i + 1000])


# Per-run figures: name → (the table it draws, the figure function, its split).
RUN_FIGURES = {
    "figures/reliability_val": ("curves/reliability_val", "reliability", "val"),
    "figures/sparsification_test": ("curves/sparsification_test", "sparsification", "test"),
}


def log_tables(
    tracking_uri: str,
    run_id: str,
    tables: Mapping[str, Any],
    figures: Mapping[str, tuple[str, str, str]] | None = None,
    label: str = "",
) -> None:
    """Write each DataFrame as ``<name>.csv`` (names may contain folders) and, for ``figures``, a PNG of
    the named table drawn by ``uavfuse.report.figures`` under ``label`` (skipped when the table has
    nothing to draw); upload them as artifacts."""
    draw = {
        "reliability": report_figures.reliability_figure,
        "sparsification": report_figures.sparsification_figure,
    }
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for name, table in tables.items():
            path = root / f"{name}.csv"
            path.parent.mkdir(parents=True, exist_ok=True)
            table.to_csv(path)
        for name, (table_name, kind, split) in (figures or {}).items():
            if table_name not in tables:
                continue
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            try:
                draw[kind]({label: [tables[table_name]]}, root / f"{name}.png", split=split)
            except report_figures.NoData:
                continue
        MlflowClient(tracking_uri).log_artifacts(run_id, tmp)


def log_records_inputs(tracking_uri: str, run_id: str, records: Mapping[str, Artifact]) -> None:
    """The records artifacts an evaluation read, as MLflow dataset inputs (name ``records/<split>/
    <modality>``, digest = the artifact key, source = its folder, context = the split)."""
    inputs = []
    for name, artifact in records.items():
        split = name.split("/", 1)[0]
        dataset = Dataset(
            name=f"records/{name}",
            digest=artifact.key,
            source_type="local",
            source=json.dumps({"uri": artifact.path.resolve().as_uri()}),
            profile=json.dumps({"num_rows": artifact.meta["result"].get("frames")}),
        )
        inputs.append(DatasetInput(dataset, tags=[InputTag(MLFLOW_DATASET_CONTEXT, split)]))
    MlflowClient(tracking_uri).log_inputs(run_id, datasets=inputs)


def end_run(tracking_uri: str, run_id: str, failed: bool = False) -> None:
    status = RunStatus.to_string(RunStatus.FAILED if failed else RunStatus.FINISHED)
    MlflowClient(tracking_uri).set_terminated(run_id, status=status)


def log_evaluation(
    tracking_uri: str,
    experiment_id: str,
    evaluation: Evaluation,
    *,
    tags: Mapping[str, Any],
    params: Mapping[str, Any],
    parent_run_id: str | None = None,
    records: Mapping[str, Artifact] | None = None,
) -> str:
    """One FINISHED evaluation child run holding the evaluation's metrics, params, tables, its figures
    (:data:`RUN_FIGURES`) and, when given, the records it read (``{"<split>/<modality>": artifact}``)
    as MLflow dataset inputs."""
    name = "-".join(
        [
            f"eval-{tags.get('fusion')}",
            f"s{tags.get('seed')}",
            f"lam{tags.get('lambda')}",
            str(tags.get("encoding", "vacuous")),
            f"theta-{tags.get('theta_cls', 'auto')}",
        ]
    )
    all_tags = {"kind": "eval", **tags, REQUESTED_AT: str(now_ms())}
    if not evaluation.has_attributes:
        all_tags["attributes"] = "missing"
    run_id = start_run(tracking_uri, experiment_id, name, all_tags, parent_run_id)
    try:
        log_params(tracking_uri, run_id, params)
        log_metrics(tracking_uri, run_id, evaluation.metrics)
        log_tables(tracking_uri, run_id, evaluation.tables, RUN_FIGURES, str(tags.get("fusion", "")))
        if records:
            log_records_inputs(tracking_uri, run_id, records)
    except BaseException:
        end_run(tracking_uri, run_id, failed=True)
        raise
    end_run(tracking_uri, run_id)
    return run_id


@dataclass(frozen=True)
class Tracking:
    """Where a study logs: the tracking URI, the experiment (name, id) and its parent run (or None)."""

    uri: str
    experiment: str
    experiment_id: str
    parent_run_id: str | None


def study_run(tracking_uri: str, experiment_id: str, study: str) -> str:
    """The study's one parent run (tag ``kind=study``), RUNNING again: the oldest one, or a new one."""
    client = MlflowClient(tracking_uri)
    found = client.search_runs(
        [experiment_id],
        filter_string="tags.kind = 'study'",
        order_by=["attributes.start_time ASC"],
        max_results=1,
    )
    if found:
        client.update_run(found[0].info.run_id, status=RunStatus.to_string(RunStatus.RUNNING))
        return found[0].info.run_id
    tags = {"kind": "study", "experiment": study, "git_sha": git_sha()}
    return start_run(tracking_uri, experiment_id, f"study-{study}", tags)


def open_tracking(cfg: DictConfig, *, parent: bool = True) -> Tracking:
    """Create the database and experiment (once, before any job) and, if asked, open the study's parent
    run (:func:`study_run`: every invocation of one study nests its runs under the same parent)."""
    uri = cfg.logger.tracking_uri or default_tracking_uri()
    artifacts = Path(cfg.paths.mlflow_artifacts).resolve() if cfg.paths.get("mlflow_artifacts") else None
    experiment_id = ensure_experiment(uri, cfg.study, artifacts)
    parent_id = study_run(uri, experiment_id, cfg.study) if parent else None
    return Tracking(uri, cfg.study, experiment_id, parent_id)


def in_multirun() -> bool:
    """Whether this process is one job of a Hydra multirun (``-m``)."""
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def parent_run_file(config: DictConfig | None = None) -> Path:
    """``<hydra.sweep.dir>/mlflow_parent_run_id`` of the current (or given) multirun."""
    sweep_dir = (config.hydra if config is not None else HydraConfig.get()).sweep.dir
    return Path(sweep_dir) / PARENT_FILE


@contextlib.contextmanager
def study_tracking(cfg: DictConfig) -> Iterator[Tracking]:
    """The study's MLflow tracking for one command: under ``-m`` the sweep's parent run (created by its
    callback before any job); otherwise the study's parent run, RUNNING while the command works and
    FINISHED (FAILED on an error) after."""
    if in_multirun():
        parent = parent_run_file().read_text().strip()
        yield replace(open_tracking(cfg, parent=False), parent_run_id=parent)
        return
    tracking = open_tracking(cfg)
    try:
        yield tracking
    except BaseException:
        end_run(tracking.uri, tracking.parent_run_id, failed=True)
        raise
    end_run(tracking.uri, tracking.parent_run_id)


def log_report_run(tracking: Tracking, kind: str, out: Path, settings: Mapping[str, Any]) -> str:
    """A FINISHED ``kind=<kind>`` run under ``tracking``'s parent holding the report folder ``out`` (as the
    artifact folder ``<kind>``) and ``settings`` as its parameters; returns its id."""
    tags = {"kind": kind, "experiment": tracking.experiment, "git_sha": git_sha()}
    run_id = start_run(tracking.uri, tracking.experiment_id, kind, tags, tracking.parent_run_id)
    try:
        log_params(tracking.uri, run_id, settings)
        MlflowClient(tracking.uri).log_artifacts(run_id, str(out), artifact_path=kind)
    except BaseException:
        end_run(tracking.uri, run_id, failed=True)
        raise
    end_run(tracking.uri, run_id)
    return run_id


def nested_training(cfg: DictConfig, tracking: Tracking) -> DictConfig:
    """``cfg`` whose training runs (Lightning's MLflow logger) are children of the study's parent run."""
    if tracking.parent_run_id is None:
        return cfg
    nested = cfg.copy()
    nested.logger.tags = {**nested.logger.tags, MLFLOW_PARENT_RUN_ID: tracking.parent_run_id}
    return nested


def log_bench(
    result: BenchResult,
    tracking_uri: str,
    experiment_id: str,
    parent_run_id: str | None = None,
    tags: Mapping[str, Any] | None = None,
) -> str:
    """One FINISHED MLflow run (a child of ``parent_run_id`` when given): tags ``kind=bench``, ``device``,
    ``input_hw`` (+ ``tags``), params = ``result.settings``, metrics = ``result.metrics()``, artifacts
    ``tables/efficiency.csv`` (the table, index = method) and ``tables/bench_stages.csv``; returns the run
    id."""
    all_tags = {**dict(tags or {}), "kind": "bench", "device": result.device, "input_hw": result.input_hw}
    run_id = start_run(tracking_uri, experiment_id, "bench", all_tags, parent_run_id)
    try:
        log_params(tracking_uri, run_id, result.settings)
        log_metrics(tracking_uri, run_id, result.metrics())
        table = result.table.rename_axis("method")
        stages = result.stages.set_index(["method", "mode", "stage"])
        log_tables(tracking_uri, run_id, {"tables/efficiency": table, "tables/bench_stages": stages})
    except BaseException:
        end_run(tracking_uri, run_id, failed=True)
        raise
    end_run(tracking_uri, run_id)
    return run_id
