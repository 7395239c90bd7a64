"""The main study (``uavfuse run`` / ``make run``): dataset → per seed both streams' stages → records →
gates → evaluation runs (+ the bench) → the report rebuilt from MLflow (:class:`MainStudy`).

Beside the study, the plain functions of the other CLI commands on the same config: :func:`train_all`
(``uavfuse train``), :func:`infer_all` (``uavfuse infer``), :func:`bench_only` (``uavfuse bench``) and
:func:`rebuild_report` (``uavfuse report``). Training is :mod:`uavfuse.workflow.streams`, evaluation
jobs are :mod:`uavfuse.workflow.evaluations`, MLflow bookkeeping is :mod:`uavfuse.workflow.mlflow_runs`.

Config (the top-level Hydra config, ``conf/config.yaml``): ``study`` (its name), ``seeds``, ``modalities``,
``img_size`` (per modality, [H, W] or null for the study's default), ``stream_workers`` (processes that
train the (seed, modality) streams side by side, the CPU's cores split between them), ``dataset``
(generate the synthetic set when the root is missing), ``eval``, ``bench``, ``report``, ``phase``,
``paths``, and the training groups ``data``, ``model``, ``train``, ``trainer``, ``logger`` of
``uavfuse.workflow.training``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

from omegaconf import DictConfig, OmegaConf

from uavfuse.bench import BenchResult, device_name, run_bench
from uavfuse.config import eval_config
from uavfuse.console import say
from uavfuse.detector import resolve_device
from uavfuse.errors import ConfigError
from uavfuse.evidential import ENCODINGS
from uavfuse.report import ReportResult
from uavfuse.studies.base import Study
from uavfuse.workflow.artifacts import ArtifactStore
from uavfuse.workflow.datasets import ensure_dataset
from uavfuse.workflow.evaluations import eval_jobs, gate_encodings, run_evaluation, study_report
from uavfuse.workflow.mlflow_runs import (
    Tracking,
    finished_run,
    in_multirun,
    log_bench,
    mark_requested,
    nested_training,
    run_identity,
    study_tracking,
)
from uavfuse.workflow.networks import load_gate, load_stage_model
from uavfuse.workflow.streams import build_streams, paired_splits, train_seed
from uavfuse.workflow.sweep import check_phase
from uavfuse.workflow.trained import MissingTrainedError, SeedArtifacts, TrainedSeed

BENCH_ENCODING = "vacuous"


@dataclass(frozen=True)
class MainResult:
    """The main job's bench (None when not run, or an identical bench run exists) and report."""

    bench: BenchResult | None
    report: ReportResult | None

    def summary(self) -> str:
        parts = [] if self.bench is None else [self.bench.table.to_string()]
        return "\n".join(parts + ([] if self.report is None else [self.report.summary()]))


class MainStudy(Study):
    """The main job (module docs): train → records → gates → evaluation runs (+ bench) → report. Under
    ``-m`` one sweep job: its evaluations only (the sweep's callback reports once). The ``eval`` phase
    of a sweep opens the artifact store read-only: it never trains."""

    name = "study"
    title = "study"

    def check(self) -> None:
        self.sweep_phase = check_phase(self.cfg)
        if not in_multirun():
            with self.phase("dataset"):
                ensure_dataset(self.cfg)

    def build(self) -> dict[int, SeedArtifacts]:
        """Every seed's trained streams, records and gates (trained when missing, unless read-only)."""
        started = time.time()
        store = ArtifactStore(self.cfg.paths.artifacts, read_only=self.sweep_phase == "eval")
        cfg = nested_training(self.cfg, self.tracking)
        with self.phase("train streams"):
            build_streams(cfg, store)
        encodings = gate_encodings(eval_config(cfg))
        with self.phase("records and gates"):
            built = {int(seed): _seed_artifacts(cfg, int(seed), store, encodings) for seed in cfg.seeds}
        self._worker_phases(built, started)
        return built

    def _worker_phases(self, built: dict[int, SeedArtifacts], since: float) -> None:
        """The parts measured where they ran (the stream workers), for the artifacts built by this run
        (finished after ``since``, epoch seconds): each stage's training per stream and each split's
        record inference, summed over seeds and streams."""
        for seed, seed_artifacts in built.items():
            trained = TrainedSeed.open(self.cfg.paths.artifacts, self.cfg.study, seed)
            for modality in self.cfg.modalities:
                for stage, artifact in trained.stages(modality).items():
                    if artifact.path.stat().st_mtime >= since:
                        seconds = artifact.meta["result"]["train_seconds"]
                        self.phases.add(f"build/train streams/{stage} {modality}", seconds)
            for split, by_modality in seed_artifacts.records.items():
                for artifact in by_modality.values():
                    if artifact.path.stat().st_mtime >= since:
                        seconds = artifact.meta["result"]["seconds"]
                        self.phases.add(f"build/train streams/records {split}", seconds)

    def evaluate(self, built: dict[int, SeedArtifacts]) -> BenchResult | None:
        """Every evaluation job as a child run of the study's parent; then the bench when enabled."""
        cfg = self.cfg
        jobs = eval_jobs(cfg.seeds, eval_config(cfg))
        for seed, seed_artifacts in built.items():
            with self.phase("evaluations"):
                load_splits = functools.cache(functools.partial(paired_splits, seed_artifacts))  # on use
                seed_jobs = [j for j in jobs if j.seed == seed]
                runs = [
                    run_evaluation(cfg, job, seed_artifacts, self.tracking, load_splits) for job in seed_jobs
                ]
            ran = sum(run is not None for run in runs)
            say(f"[seed {seed}] evaluations  {ran} run, {len(seed_jobs) - ran} already in MLflow (skipped)")
        if in_multirun() or not cfg.bench.enabled:
            return None
        with self.phase("bench"):
            return bench_study(cfg, self.tracking)

    def report(self, bench: BenchResult | None) -> MainResult:
        """``reports/<study>/`` rebuilt from the study's MLflow runs (when ``report.enabled``)."""
        return MainResult(bench, study_report(self.cfg) if self.cfg.report.enabled else None)


def _seed_artifacts(cfg: DictConfig, seed: int, store: ArtifactStore, encodings: list[str]) -> SeedArtifacts:
    """A training phase trains (or reuses) ``seed``; an evaluation phase (read-only store) opens it."""
    if store.read_only:
        return TrainedSeed.open(store.root, cfg.study, seed).seed_artifacts(encodings)
    return train_seed(cfg, seed, store, gate_encodings=encodings)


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
    return study_report(cfg)
