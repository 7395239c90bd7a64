"""The study driver: dataset → per seed both streams' stages → records → gate → evaluation runs → report.

Everything expensive is an artifact (``uavfuse.pipeline.artifacts``), so a second invocation, or an
evaluation job of a sweep, reuses what exists and trains nothing. Evaluation runs are MLflow children
of one parent run per invocation; a job whose identity (experiment, tags, input artifact keys) already
has a FINISHED run is skipped, so the aggregation never counts a configuration twice.

Config (the top-level Hydra config, ``conf/config.yaml``): ``study`` (its name), ``seeds``, ``modalities``,
``img_size`` (per modality, [H, W] or null for the study's default), ``stream_workers`` (processes that
train the (seed, modality) streams side by side, the CPU's cores split between them), ``dataset``
(generate the synthetic set when the root is missing), ``eval`` (:class:`EvalConfig`), ``bench``,
``paths``, and the training groups ``data``, ``model``, ``train``, ``trainer``, ``logger`` of
``uavfuse.pipeline.train``.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uavfuse.data.synth.writer import MANIFEST as SYNTH_MANIFEST
from uavfuse.errors import ConfigError
from uavfuse.evaluation import SPLITS, THETA_GRID, evaluate_method
from uavfuse.evaluation.job import CALIBRATION_SPLIT, check_acc_variant, check_theta
from uavfuse.evaluation.version import code_version
from uavfuse.evidential import ENCODINGS
from uavfuse.pipeline.artifacts import Artifact, ArtifactStore, MissingArtifactError
from uavfuse.pipeline.infer import infer_stream
from uavfuse.pipeline.methods import METHODS
from uavfuse.pipeline.paired import PairedFrames, pair_records
from uavfuse.pipeline.records import read_records
from uavfuse.pipeline.tracking import (
    default_tracking_uri,
    ensure_experiment,
    finished_run,
    git_sha,
    log_evaluation,
    mark_requested,
    run_identity,
    start_run,
)
from uavfuse.pipeline.train import load_gate, train_gate, train_stream

log = logging.getLogger(__name__)
RECORD_SPLITS = ("train", "val", "test")
LAMBDA_METHODS = ("dbf", "dbf_doc")


@dataclass
class EvalConfig:
    """Which evaluations a study runs (``conf/eval``). ``lambdas`` apply to dbf/dbf_doc only (the other
    methods do not depend on λ and run once, tagged λ = ``default_lambda``); ``theta_cls`` is ``auto``
    (calibrated on val) or a number in (0, 1]; ``acc_variant`` one of antiuav, edtc, sa."""

    methods: list[str] = field(default_factory=lambda: list(METHODS))
    lambdas: list[float] = field(default_factory=lambda: [1.0])
    default_lambda: float = 1.0
    encodings: list[str] = field(default_factory=lambda: ["vacuous"])
    theta_cls: Any = "auto"
    acc_variant: str = "antiuav"


@dataclass(frozen=True)
class EvalJob:
    seed: int
    method: str
    lam: float
    encoding: str

    @property
    def tags(self) -> dict[str, str]:
        return {
            "seed": str(self.seed),
            "fusion": self.method,
            "lambda": str(float(self.lam)),
            "encoding": self.encoding,
        }


def eval_config(cfg: DictConfig | Mapping[str, Any]) -> EvalConfig:
    node = OmegaConf.merge(OmegaConf.structured(EvalConfig), cfg.get("eval") or {})
    ev = EvalConfig(**OmegaConf.to_container(node, resolve=True))
    unknown = sorted(set(ev.methods) - set(METHODS)) + sorted(set(ev.encodings) - set(ENCODINGS))
    if unknown:
        raise ConfigError(
            f"eval: unknown methods/encodings {unknown}; methods {METHODS}, encodings {ENCODINGS}"
        )
    check_theta(ev.theta_cls)
    check_acc_variant(ev.acc_variant)
    return ev


JOB_AXES = ("methods", "lambdas", "default_lambda", "encodings")


def eval_settings(job: EvalJob, ev: EvalConfig) -> dict[str, Any]:
    """The full configuration of one evaluation (logged as ``eval.*`` params, part of its identity):
    the job's method, λ and encoding, every other :class:`EvalConfig` setting (so a setting added
    there enters the identity by itself), the θ grid, the splits and the calibration split."""
    others = {k: v for k, v in dataclasses.asdict(ev).items() if k not in JOB_AXES}
    return {
        "method": job.method,
        "lambda": float(job.lam),
        "encoding": job.encoding,
        **others,
        "theta_cls": str(ev.theta_cls),
        "theta_grid": list(THETA_GRID) if ev.theta_cls == "auto" else [],
        "splits": list(SPLITS),
        "calibration_split": CALIBRATION_SPLIT,
    }


def eval_jobs(seeds: Sequence[int], ev: EvalConfig) -> list[EvalJob]:
    """Every (seed, method, λ, encoding) an experiment evaluates; λ varies only for the DBF methods."""
    jobs = []
    for seed, method, encoding in itertools.product(seeds, ev.methods, ev.encodings):
        lams = ev.lambdas if method in LAMBDA_METHODS else [ev.default_lambda]
        jobs += [EvalJob(int(seed), method, float(lam), encoding) for lam in lams]
    return jobs


def stream_cfg(cfg: DictConfig, modality: str) -> DictConfig:
    """``cfg`` with ``data.img_size`` set to this modality's input size."""
    sized = OmegaConf.to_container(cfg, resolve=True)
    sized["data"]["img_size"] = (cfg.get("img_size") or {}).get(modality)
    return OmegaConf.create(sized)


@dataclass(frozen=True)
class SeedArtifacts:
    """What evaluation of one seed consumes: records[split][modality] and the gate per encoding (a gate
    learns from beliefs under one encoding and is applied under that encoding only)."""

    records: Mapping[str, Mapping[str, Artifact]]
    gates: Mapping[str, Artifact]

    def input_keys(self, splits: Sequence[str], encoding: str, method: str) -> dict[str, str]:
        """The artifact keys an evaluation of ``method`` under ``encoding`` reads."""
        keys = {f"{s}/{m}": a.key for s in splits for m, a in self.records[s].items()}
        if method == "gated":
            keys["gate"] = self.gate(encoding).key
        return keys

    def gate(self, encoding: str) -> Artifact:
        if encoding not in self.gates:
            raise ConfigError(f"no gate trained for encoding {encoding!r} (trained: {sorted(self.gates)})")
        return self.gates[encoding]

    def seconds_per_frame(self, split: str) -> dict[str, float]:
        """Each stream's record inference wall time per frame on ``split`` (its artifact's meta)."""
        out = {}
        for modality, artifact in self.records[split].items():
            result = artifact.meta["result"]
            out[modality] = float(result["seconds"]) / max(int(result["frames"]), 1)
        return out


def build_stream(cfg: DictConfig, modality: str, seed: int, store: ArtifactStore) -> dict[str, Artifact]:
    """One stream's stages, then its records on every split (reused if present): {split: records}."""
    scfg = stream_cfg(cfg, modality)
    stages = train_stream(scfg, modality, seed, store)
    weights = stages["evidential"]
    return {split: infer_stream(scfg, modality, split, weights, store) for split in RECORD_SPLITS}


def stream_is_built(cfg: DictConfig, modality: str, seed: int, store: ArtifactStore) -> bool:
    """Whether every artifact of :func:`build_stream` exists (checked without building anything)."""
    try:
        build_stream(cfg, modality, seed, ArtifactStore(store.root, read_only=True))
    except MissingArtifactError:
        return False
    return True


def _die_with_parent(parent: int) -> None:
    """Pool initializer: a daemon thread ends this worker once ``parent``, the study process, is no
    longer its parent (it died, even by SIGKILL), so a killed main job leaves no trainer running; the
    stage resumes from its last checkpoint on the next run."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _build_stream_process(cfg: dict, modality: str, seed: int, store_root: str, threads: int) -> None:
    import torch

    multiprocessing.set_start_method(None, force=True)  # data workers fork as in a plain run, not spawn
    torch.set_num_threads(threads)
    build_stream(OmegaConf.create(cfg), modality, seed, ArtifactStore(store_root))


def build_streams(cfg: DictConfig, store: ArtifactStore) -> None:
    """Build every (seed, modality) stream of ``cfg`` in ``cfg.stream_workers`` spawned processes, each
    with an equal share of this process's cores as torch threads (small convolutions scale poorly over
    threads, so on a 2-core CPU two single-threaded streams train about 1.4× faster than one after the
    other). A no-op for one worker or when everything is built: :func:`train_seed` then builds (or
    reuses) the streams in process. The artifact store's locks keep concurrent builders apart."""
    workers = cfg.get("stream_workers")
    workers = 1 if workers is None else int(workers)
    if workers < 1:
        raise ConfigError(f"stream_workers must be >= 1, got {workers}")
    if workers == 1 or store.read_only:
        return
    tasks = [(m, int(seed)) for seed in cfg.seeds for m in cfg.modalities]
    tasks = [(m, seed) for m, seed in tasks if not stream_is_built(cfg, m, seed, store)]
    workers = min(workers, len(tasks))
    if workers <= 1:
        return
    threads = max(1, len(os.sched_getaffinity(0)) // workers)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    context = multiprocessing.get_context("spawn")
    watch = {"initializer": _die_with_parent, "initargs": (os.getpid(),)}
    with ProcessPoolExecutor(workers, mp_context=context, **watch) as pool:
        root = str(store.root)
        futures = [pool.submit(_build_stream_process, resolved, m, seed, root, threads) for m, seed in tasks]
        try:
            for future in futures:
                future.result()
        except BaseException:  # a failed or interrupted stream stops the queue (running ones finish)
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def train_seed(
    cfg: DictConfig, seed: int, store: ArtifactStore, *, gate_encodings: Sequence[str] = ()
) -> SeedArtifacts:
    """Both streams' stages and records on every split, then one gate per encoding in
    ``gate_encodings``, for ``seed`` (reused if present)."""
    records: dict[str, dict[str, Artifact]] = {s: {} for s in RECORD_SPLITS}
    for modality in cfg.modalities:
        for split, artifact in build_stream(cfg, modality, seed, store).items():
            records[split][modality] = artifact
    gates = {e: train_gate(cfg, seed, records["train"], store, encoding=e) for e in gate_encodings}
    return SeedArtifacts(records, gates)


def gate_encodings(ev: EvalConfig) -> list[str]:
    """The encodings a gate is trained for: every evaluated encoding when ``gated`` is evaluated."""
    return list(ev.encodings) if "gated" in ev.methods else []


def paired_splits(seed_artifacts: SeedArtifacts, splits: Sequence[str] = SPLITS) -> dict[str, PairedFrames]:
    return {
        s: pair_records({m: read_records(a.path) for m, a in seed_artifacts.records[s].items()})
        for s in splits
    }


@dataclass(frozen=True)
class Tracking:
    uri: str
    experiment: str
    experiment_id: str
    parent_run_id: str | None


def open_tracking(cfg: DictConfig, *, parent: bool = True) -> Tracking:
    """Create the database and experiment (once, before any job) and, if asked, the study's parent run."""
    uri = cfg.logger.tracking_uri or default_tracking_uri()
    artifacts = Path(cfg.paths.mlflow_artifacts).resolve() if cfg.paths.get("mlflow_artifacts") else None
    experiment_id = ensure_experiment(uri, cfg.study, artifacts)
    parent_id = None
    if parent:
        tags = {"kind": "study", "experiment": cfg.study, "git_sha": git_sha()}
        parent_id = start_run(uri, experiment_id, f"study-{cfg.study}", tags)
    return Tracking(uri, cfg.study, experiment_id, parent_id)


def dataset_kind(cfg: DictConfig) -> str:
    """``synthetic`` when the dataset root holds the synthetic generator's manifest, else ``real``."""
    return "synthetic" if (Path(cfg.data.root).expanduser() / SYNTH_MANIFEST).is_file() else "real"


def run_evaluation(
    cfg: DictConfig, job: EvalJob, seed_artifacts: SeedArtifacts, tracking: Tracking, splits=None
) -> str | None:
    """Evaluate one job and log it as a child run. Its identity covers the experiment, the seed, the
    full evaluation settings (:func:`eval_settings`), the input artifact keys and the evaluation
    code's version; an identity with a FINISHED run is not evaluated again (returns None), and that
    run is marked as requested now, so the report takes it as its cell's latest."""
    ev = eval_config(cfg)
    settings = eval_settings(job, ev)
    inputs = seed_artifacts.input_keys(SPLITS, job.encoding, job.method)
    version = code_version()
    identity = run_identity(tracking.experiment, job.seed, settings, inputs, version)
    existing = finished_run(tracking.uri, tracking.experiment_id, identity)
    if existing:
        mark_requested(tracking.uri, existing)
        log.info("evaluation %s exists (run %s), skipped", job, existing)
        return None
    splits = splits if splits is not None else paired_splits(seed_artifacts)
    gate = load_gate(seed_artifacts.gate(job.encoding)) if job.method == "gated" else None
    evaluation = evaluate_method(
        splits,
        job.method,
        lam=job.lam,
        encoding=job.encoding,
        theta=ev.theta_cls,
        gate=gate,
        acc_variant=ev.acc_variant,
        stream_seconds={s: seed_artifacts.seconds_per_frame(s) for s in splits},
    )
    tags = {
        **job.tags,
        "theta_cls": str(ev.theta_cls),
        "acc_variant": ev.acc_variant,
        "experiment": tracking.experiment,
        "dataset": dataset_kind(cfg),
        "git_sha": git_sha(),
        "code_version": version,
        "identity": identity,
    }
    params = {"eval": {**settings, "code_version": version}, "inputs": inputs}
    return log_evaluation(
        tracking.uri,
        tracking.experiment_id,
        evaluation,
        tags=tags,
        params=params,
        parent_run_id=tracking.parent_run_id,
    )


def run_study(cfg: DictConfig, store: ArtifactStore, tracking: Tracking) -> Tracking:
    """Train what is missing (unless ``store`` is read-only) and evaluate every job of ``cfg`` as a child
    of ``tracking``'s parent run."""
    ev = eval_config(cfg)
    jobs = eval_jobs(cfg.seeds, ev)
    build_streams(cfg, store)
    for seed in cfg.seeds:
        seed_artifacts = train_seed(cfg, int(seed), store, gate_encodings=gate_encodings(ev))
        splits = paired_splits(seed_artifacts)
        for job in (j for j in jobs if j.seed == seed):
            run_evaluation(cfg, job, seed_artifacts, tracking, splits)
    return tracking
