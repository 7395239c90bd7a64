"""Evaluation jobs of a study: which (seed, method, λ, encoding) it evaluates, and one job as an MLflow run.

An evaluation's identity (:func:`run_evaluation`) covers the experiment, the seed, its full settings
(:func:`eval_settings`), the input artifact keys and the evaluation code's version; a job whose
identity already has a FINISHED run is not evaluated again, so the aggregation never counts a
configuration twice and a changed setting is always evaluated anew.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mlflow.tracking import MlflowClient
from omegaconf import DictConfig

from uavfuse.config import EvalConfig, eval_config
from uavfuse.evaluation import THETA_GRID, evaluate_method
from uavfuse.evaluation.job import CALIBRATION_SPLIT
from uavfuse.evaluation.statistics import stats_config
from uavfuse.evaluation.version import code_version
from uavfuse.fusion.methods import LAMBDA_METHODS, Method
from uavfuse.names import EVAL_SPLITS
from uavfuse.records.paired import PairedFrames
from uavfuse.report import ReportResult, build_report
from uavfuse.report.collect import CELL
from uavfuse.workflow.datasets import dataset_kind
from uavfuse.workflow.mlflow_runs import (
    Tracking,
    finished_run,
    git_sha,
    log_evaluation,
    mark_requested,
    run_identity,
)
from uavfuse.workflow.networks import load_gate
from uavfuse.workflow.streams import paired_splits
from uavfuse.workflow.trained import SeedArtifacts, write_theta

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalJob:
    """One evaluation: a table cell of the report (its :attr:`tags`, the run-tag contract of
    ``uavfuse.report.collect.CELL``)."""

    seed: int
    method: Method
    theta_cls: str = "auto"

    @property
    def tags(self) -> dict[str, str]:
        values = {
            "seed": str(self.seed),
            "fusion": self.method.name,
            "lambda": str(self.method.lam),
            "encoding": self.method.encoding,
            "theta_cls": str(self.theta_cls),
        }
        return {name: values[name] for name in CELL}


JOB_AXES = ("methods", "lambdas", "default_lambda", "encodings")


def eval_settings(job: EvalJob, ev: EvalConfig) -> dict[str, Any]:
    """The full configuration of one evaluation (logged as ``eval.*`` params, part of its identity):
    the job's method, λ and encoding, every other :class:`EvalConfig` setting (so a setting added
    there enters the identity by itself), the θ grid, the splits and the calibration split."""
    others = {k: v for k, v in dataclasses.asdict(ev).items() if k not in JOB_AXES}
    return {
        "method": job.method.name,
        "lambda": job.method.lam,
        "encoding": job.method.encoding,
        **others,
        "theta_cls": str(ev.theta_cls),
        "theta_grid": list(THETA_GRID) if ev.theta_cls == "auto" else [],
        "splits": list(EVAL_SPLITS),
        "calibration_split": CALIBRATION_SPLIT,
    }


def expand_jobs(
    seeds: Sequence[int],
    methods: Sequence[str],
    lambdas: Sequence[float],
    encodings: Sequence[str],
    thetas: Sequence[Any],
    default_lambda: float = 1.0,
) -> list[EvalJob]:
    """Every evaluation over these axes; λ varies only for the DBF methods (the others run once, at
    ``default_lambda``). The one expansion rule of a study's runs (its jobs, a sweep's expected cells)."""
    jobs = []
    for seed, method, encoding, theta in itertools.product(seeds, methods, encodings, thetas):
        lams = lambdas if method in LAMBDA_METHODS else [default_lambda]
        jobs += [EvalJob(int(seed), Method(method, lam, encoding), str(theta)) for lam in lams]
    return list(dict.fromkeys(jobs))


def eval_jobs(seeds: Sequence[int], ev: EvalConfig) -> list[EvalJob]:
    """Every (seed, method, λ, encoding) an experiment evaluates, at its θ_cls mode."""
    return expand_jobs(seeds, ev.methods, ev.lambdas, ev.encodings, [ev.theta_cls], ev.default_lambda)


def gate_encodings(ev: EvalConfig) -> list[str]:
    """The encodings a gate is trained for: every evaluated encoding when ``gated`` is evaluated."""
    return list(ev.encodings) if "gated" in ev.methods else []


def study_report(cfg: DictConfig, expected: list[dict[str, object]] | None = None) -> ReportResult:
    """``reports/<study>/`` from the study's MLflow runs; ``expected``: the table cells the report must
    find (default: those of the config's jobs), missing or failed ones are listed."""
    if expected is None:
        expected = [job.tags for job in eval_jobs(cfg.seeds, eval_config(cfg))]
    return build_report(
        cfg.logger.tracking_uri,
        cfg.study,
        out_dir=Path(cfg.paths.reports) / cfg.study,
        expected=expected,
        stats=stats_config(cfg.stats),
    )


def run_evaluation(
    cfg: DictConfig,
    job: EvalJob,
    seed_artifacts: SeedArtifacts,
    tracking: Tracking,
    load_splits: Callable[[], Mapping[str, PairedFrames]] | None = None,
) -> str | None:
    """Evaluate one job and log it as a child run. Its identity covers the experiment, the seed, the
    full evaluation settings (:func:`eval_settings`), the input artifact keys and the evaluation
    code's version; an identity with a FINISHED run is not evaluated again (returns None), and that
    run is marked as requested now, so the report takes it as its cell's latest. ``load_splits``
    gives the paired records (default: read them), called only when the job is evaluated. A job with
    θ_cls calibrated on val (``auto``) records that θ in the study's manifest, evaluated or not."""
    ev = eval_config(cfg)
    settings = eval_settings(job, ev)
    inputs = seed_artifacts.input_keys(EVAL_SPLITS, job.method.encoding, job.method.name)
    version = code_version()
    identity = run_identity(tracking.experiment, job.seed, settings, inputs, version)
    existing = finished_run(tracking.uri, tracking.experiment_id, identity)
    if existing:
        mark_requested(tracking.uri, existing)
        log.debug("evaluation %s exists (run %s), skipped", job, existing)
        theta = MlflowClient(tracking.uri).get_run(existing).data.metrics[f"{CALIBRATION_SPLIT}/theta_cls"]
        _record_theta(cfg, job, theta, inputs, existing)
        return None
    splits = load_splits() if load_splits is not None else paired_splits(seed_artifacts)
    gate = load_gate(seed_artifacts.gate(job.method.encoding)) if job.method.name == "gated" else None
    evaluation = evaluate_method(
        splits,
        job.method,
        theta=ev.theta_cls,
        gate=gate,
        acc_variant=ev.acc_variant,
        stream_seconds={s: seed_artifacts.seconds_per_frame(s) for s in splits},
    )
    tags = {
        **job.tags,
        "acc_variant": ev.acc_variant,
        "experiment": tracking.experiment,
        "dataset": dataset_kind(cfg),
        "git_sha": git_sha(),
        "code_version": version,
        "identity": identity,
    }
    params = {"eval": {**settings, "code_version": version}, "inputs": inputs}
    run_id = log_evaluation(
        tracking.uri,
        tracking.experiment_id,
        evaluation,
        tags=tags,
        params=params,
        parent_run_id=tracking.parent_run_id,
        records={f"{s}/{m}": a for s in EVAL_SPLITS for m, a in seed_artifacts.records[s].items()},
    )
    _record_theta(cfg, job, evaluation.metrics[f"{CALIBRATION_SPLIT}/theta_cls"], inputs, run_id)
    return run_id


def _record_theta(
    cfg: DictConfig, job: EvalJob, theta: float, inputs: Mapping[str, str], run_id: str
) -> None:
    """The manifest's ``theta-<method>-<λ>-<encoding>`` part of a job whose θ was calibrated on val."""
    if job.theta_cls == "auto":
        write_theta(
            cfg.paths.artifacts,
            cfg.study,
            job.seed,
            job.method,
            theta=theta,
            inputs=inputs,
            run_id=run_id,
        )
