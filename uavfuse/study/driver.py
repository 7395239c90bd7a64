"""The study driver: dataset → per seed both streams' stages → records → gates → evaluation runs → report.

The plain functions the CLI's Hydra tasks call (``uavfuse.cli``): :func:`main_job` (``uavfuse run``, or
one job of a sweep under ``-m``), :func:`train_all`, :func:`infer_all`, :func:`bench_only` and
:func:`rebuild_report`. Training is :mod:`uavfuse.study.streams`, evaluation jobs are
:mod:`uavfuse.study.evaluations`, MLflow bookkeeping is :mod:`uavfuse.study.mlflow_runs`.

Config (the top-level Hydra config, ``conf/config.yaml``): ``study`` (its name), ``seeds``, ``modalities``,
``img_size`` (per modality, [H, W] or null for the study's default), ``stream_workers`` (processes that
train the (seed, modality) streams side by side, the CPU's cores split between them), ``dataset``
(generate the synthetic set when the root is missing), ``eval``, ``bench``, ``report``, ``phase``,
``paths``, and the training groups ``data``, ``model``, ``train``, ``trainer``, ``logger`` of
``uavfuse.study.training``.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from uavfuse.bench import BenchResult, device_name, run_bench
from uavfuse.config import eval_config
from uavfuse.console import say
from uavfuse.data import AntiUAVDataset
from uavfuse.data.synth import generate_dataset
from uavfuse.detector import resolve_device
from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evidential import ENCODINGS
from uavfuse.report import ReportResult, build_report
from uavfuse.study.artifacts import ArtifactStore
from uavfuse.study.evaluations import eval_jobs, gate_encodings, run_evaluation
from uavfuse.study.mlflow_runs import (
    Tracking,
    end_run,
    finished_run,
    git_sha,
    log_bench,
    log_params,
    mark_requested,
    nested_training,
    open_tracking,
    run_identity,
    start_run,
)
from uavfuse.study.networks import load_gate, load_stage_model
from uavfuse.study.streams import build_streams, paired_splits, train_seed
from uavfuse.study.trained import MissingTrainedError, SeedArtifacts, TrainedSeed

PARENT_FILE = "mlflow_parent_run_id"
BENCH_ENCODING = "vacuous"
PHASES = ("all", "train", "eval")


def in_multirun() -> bool:
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def parent_run_file(config: DictConfig | None = None) -> Path:
    """``<hydra.sweep.dir>/mlflow_parent_run_id`` of the current (or given) multirun."""
    sweep_dir = (config.hydra if config is not None else HydraConfig.get()).sweep.dir
    return Path(sweep_dir) / PARENT_FILE


def check_phase(cfg: DictConfig) -> str:
    phase = cfg.get("phase", "all")
    if phase not in PHASES:
        raise ConfigError(f"phase must be all, train or eval, got {phase!r}")
    return phase


def ensure_dataset(cfg: DictConfig) -> Path:
    """The dataset root, generating the synthetic set first when ``dataset.generate`` (a no-op when the
    same synthetic config is already there). Real data must exist: a clear error names the root."""
    if cfg.dataset.generate:
        generate_dataset(
            cfg.dataset.synth, Path(cfg.data.root).expanduser(), num_workers=int(cfg.data.num_workers) or 1
        )
    return check_dataset(cfg)


def check_dataset(cfg: DictConfig) -> Path:
    """The dataset root ``data.root``, which must hold a usable train, val and test split (a
    DatasetError naming ``data.root`` otherwise); nothing is generated."""
    root = Path(cfg.data.root).expanduser()
    for split in ("train", "val", "test"):
        try:
            AntiUAVDataset(root, split)
        except DatasetError as err:
            hint = "" if cfg.dataset.generate else "; pass data.root=<the Anti-UAV RGB-T root>"
            raise DatasetError(f"data.root={root}: no usable {split} split ({err}){hint}") from err
    return root


def run_study(cfg: DictConfig, store: ArtifactStore, tracking: Tracking) -> Tracking:
    """Train what is missing (unless ``store`` is read-only) and evaluate every job of ``cfg`` as a child
    of ``tracking``'s parent run."""
    ev = eval_config(cfg)
    jobs = eval_jobs(cfg.seeds, ev)
    cfg = nested_training(cfg, tracking)
    build_streams(cfg, store)
    for seed in cfg.seeds:
        seed_artifacts = _seed_artifacts(cfg, int(seed), store, gate_encodings(ev))
        load_splits = functools.cache(functools.partial(paired_splits, seed_artifacts))  # read if needed
        seed_jobs = [j for j in jobs if j.seed == seed]
        runs = [run_evaluation(cfg, job, seed_artifacts, tracking, load_splits) for job in seed_jobs]
        ran = sum(run is not None for run in runs)
        say(f"[seed {seed}] evaluations  {ran} run, {len(seed_jobs) - ran} already in MLflow (skipped)")
    return tracking


def _seed_artifacts(cfg: DictConfig, seed: int, store: ArtifactStore, encodings: list[str]) -> SeedArtifacts:
    """A training phase trains (or reuses) ``seed``; an evaluation phase (read-only store) opens it."""
    if store.read_only:
        return TrainedSeed.open(store.root, cfg.study, seed).seed_artifacts(encodings)
    return train_seed(cfg, seed, store, gate_encodings=encodings)


def expected_runs(cfg: DictConfig) -> list[dict[str, object]]:
    """The table cells of every evaluation the experiment declares (the report's missing-run check)."""
    return [job.tags for job in eval_jobs(cfg.seeds, eval_config(cfg))]


def build_study_report(cfg: DictConfig, expected: list[dict[str, object]] | None = None) -> ReportResult:
    """``reports/<study>/`` from the study's MLflow runs (``expected``: default the config's jobs)."""
    return build_report(
        cfg.logger.tracking_uri,
        cfg.study,
        out_dir=Path(cfg.paths.reports) / cfg.study,
        expected=expected if expected is not None else expected_runs(cfg),
    )


def bench_study(cfg: DictConfig, tracking: Tracking) -> BenchResult | None:
    """Time every method end to end with the first seed's trained streams; logs a ``kind=bench`` run.
    A bench of the same networks, settings and device that already has a FINISHED run is not run
    again (returns None): a rerun with nothing to do adds no run. The seed's trained ``vacuous`` gate is
    timed for ``gated`` when the study trained one (an untrained one costs the same)."""
    seed = int(cfg.seeds[0])
    trained = TrainedSeed.open(cfg.paths.artifacts, cfg.study, seed)
    weights = {m: trained.detector(m) for m in cfg.modalities}
    try:
        gate = trained.gate(BENCH_ENCODING)
    except MissingTrainedError:
        gate = None
    settings = {
        "bench": OmegaConf.to_container(cfg.bench, resolve=True),
        "methods": list(eval_config(cfg).methods),
        "img_size": OmegaConf.to_container(cfg.img_size, resolve=True),
        "device": device_name(resolve_device(cfg.trainer.accelerator)),
    }
    inputs = {m: a.key for m, a in weights.items()} | ({} if gate is None else {"gate": gate.key})
    identity = run_identity(tracking.experiment, seed, settings, inputs, "bench")
    existing = finished_run(tracking.uri, tracking.experiment_id, identity)
    if existing:
        mark_requested(tracking.uri, existing)
        return None
    models = {m: load_stage_model(a) for m, a in weights.items()}
    result = run_bench(
        models,
        cfg.data.root,
        split=cfg.bench.split,
        img_size=OmegaConf.to_container(cfg.img_size, resolve=True),
        device=cfg.trainer.accelerator,
        batch_size=int(cfg.bench.batch_size),
        warmup=int(cfg.bench.warmup),
        repeats=int(cfg.bench.repeats),
        methods=eval_config(cfg).methods,
        gate=None if gate is None else load_gate(gate),
    )
    tags = {"seed": seed, "identity": identity}
    log_bench(result, tracking.uri, tracking.experiment_id, tracking.parent_run_id, tags)
    return result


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


def log_report_run(cfg: DictConfig, kind: str, out: Path, settings: dict) -> str:
    """A ``kind=<kind>`` MLflow run under the study's parent holding the report folder ``out`` (as the
    artifact folder ``<kind>``) and ``settings`` as its parameters; returns its id."""
    import mlflow

    with study_tracking(cfg) as tracking:
        tags = {"kind": kind, "experiment": tracking.experiment, "git_sha": git_sha()}
        run_id = start_run(tracking.uri, tracking.experiment_id, kind, tags, tracking.parent_run_id)
        log_params(tracking.uri, run_id, settings)
        mlflow.MlflowClient(tracking.uri).log_artifacts(run_id, str(out), artifact_path=kind)
        end_run(tracking.uri, run_id)
    return run_id


def main_job(cfg: DictConfig) -> tuple[BenchResult | None, ReportResult | None]:
    """The main job (``uavfuse run`` / ``make run``): the study, then the bench and the report as
    configured (``bench`` is None when an identical bench run exists). Under ``-m`` one sweep job: no
    bench, no report (the sweep's callback reports once)."""
    phase = check_phase(cfg)
    store = ArtifactStore(cfg.paths.artifacts, read_only=phase == "eval")
    if not in_multirun():
        ensure_dataset(cfg)
    with study_tracking(cfg) as tracking:
        run_study(cfg, store, tracking)
        if in_multirun():
            return None, None
        bench = bench_study(cfg, tracking) if cfg.bench.enabled else None
    return bench, build_study_report(cfg) if cfg.report.enabled else None


def train_all(cfg: DictConfig) -> dict[int, SeedArtifacts]:
    """Train (or reuse) both streams' stages and a gate per encoding for every seed; no evaluation."""
    if not in_multirun():
        ensure_dataset(cfg)
    store = ArtifactStore(cfg.paths.artifacts)
    with study_tracking(cfg) as tracking:
        cfg = nested_training(cfg, tracking)
        build_streams(cfg, store)
        return {int(s): train_seed(cfg, int(s), store, gate_encodings=ENCODINGS) for s in cfg.seeds}


def infer_all(cfg: DictConfig) -> dict[int, SeedArtifacts]:
    """Per-frame records of both streams on train/val/test for every seed (trains what is missing)."""
    ensure_dataset(cfg)
    store = ArtifactStore(cfg.paths.artifacts)
    with study_tracking(cfg) as tracking:
        cfg = nested_training(cfg, tracking)
        build_streams(cfg, store)
        return {int(seed): train_seed(cfg, int(seed), store) for seed in cfg.seeds}


def bench_only(cfg: DictConfig) -> BenchResult | None:
    """``uavfuse bench``: the efficiency run alone (trains what is missing) under the study's parent run;
    None when an identical bench run exists."""
    ensure_dataset(cfg)
    with study_tracking(cfg) as tracking:
        store = ArtifactStore(cfg.paths.artifacts)
        train_seed(nested_training(cfg, tracking), int(cfg.seeds[0]), store, gate_encodings=[BENCH_ENCODING])
        return bench_study(cfg, tracking)


def rebuild_report(cfg: DictConfig) -> ReportResult:
    """``reports/<study>/`` from MLflow alone, stating which expected runs are missing or failed."""
    if not cfg.logger.tracking_uri:
        raise ConfigError("logger.tracking_uri is empty: the report needs the study's MLflow database")
    return build_study_report(cfg)
