"""Hydra multirun support: one study = one parent run, N jobs = N child runs, a report at the end.

How training stays single per (seed, modality, stage) when jobs run in parallel: **two phases**.
``make sweep`` first runs ``uavfuse train -m`` with the evaluation axes pinned, so the only swept axis
left is the seed (one training job per seed), then ``uavfuse -m … phase=eval``, whose jobs open the
artifact store read-only: an evaluation job never trains, and fails with a clear message if its
training artifacts are missing. Independently of the phases, artifact building is locked per key
(``ArtifactStore``), so even a single-phase parallel sweep trains each artifact once.

:class:`StudySweepCallback` (``hydra.callbacks`` in ``conf/config.yaml``) creates the database, the
experiment and the parent run in ``on_multirun_start``, before any job starts, and writes the parent
run id into the sweep folder where every job (local or on Slurm) reads it; ``on_multirun_end`` closes
the parent run and builds the report against the runs the sweep declared (:func:`expected_runs`), so
missing or failed jobs are listed rather than silently averaged away.
"""

from __future__ import annotations

import logging
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from uavfuse.config import check_study_config
from uavfuse.errors import ConfigError
from uavfuse.workflow.datasets import ensure_dataset
from uavfuse.workflow.evaluations import expand_jobs, study_report
from uavfuse.workflow.mlflow_runs import end_run, open_tracking, parent_run_file

log = logging.getLogger(__name__)
SWEPT_AXES = ("seeds", "eval.methods", "eval.lambdas", "eval.encodings", "eval.theta_cls")
PHASES = ("all", "train", "eval")


def check_phase(cfg: DictConfig) -> str:
    """``phase``: ``all`` (one process trains and evaluates), or a sweep's ``train`` / ``eval`` phase."""
    phase = cfg.get("phase", "all")
    if phase not in PHASES:
        raise ConfigError(f"phase must be all, train or eval, got {phase!r}")
    return phase


def sweep_axes(config: DictConfig) -> dict[str, list[Any]]:
    """Every value each study axis takes in this sweep: the experiment's ``hydra.sweeper.params``
    overridden by command-line sweeps, else the config's own value (one job's worth)."""
    params = OmegaConf.to_container(config.hydra.sweeper.params or {}, resolve=False)
    overrides = [f"{k}={v}" for k, v in params.items()] + list(config.hydra.overrides.task)
    values: dict[str, list[Any]] = {}
    for override in OverridesParser.create().parse_overrides(overrides):
        key = override.get_key_element().lstrip("+~")
        if key in SWEPT_AXES:
            values[key] = (
                list(override.sweep_iterator()) if override.is_sweep_override() else [override.value()]
            )
    for key in SWEPT_AXES:
        values.setdefault(
            key, [OmegaConf.to_container(OmegaConf.create({"v": OmegaConf.select(config, key)}))["v"]]
        )
    return values


def _union(lists: list[Any]) -> list[Any]:
    out: list[Any] = []
    for value in lists:
        for item in value if isinstance(value, list) else [value]:
            if item not in out:
                out.append(item)
    return out


def expected_runs(config: DictConfig) -> list[dict[str, object]]:
    """The table cells of every evaluation the sweep declares: the union of the jobs' axes."""
    axes = {k: _union(v) for k, v in sweep_axes(config).items()}
    jobs = expand_jobs(
        axes["seeds"],
        axes["eval.methods"],
        axes["eval.lambdas"],
        axes["eval.encodings"],
        axes["eval.theta_cls"],
        config.eval.default_lambda,
    )
    return [job.tags for job in jobs]


class StudySweepCallback(Callback):
    """Creates the MLflow database, experiment and parent run before a multirun's jobs; reports after."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        check_study_config(config)  # a bad key fails here, before any job is launched
        phase = check_phase(config)
        if phase != "eval":
            ensure_dataset(config)  # generated once here, never by racing jobs
        tracking = open_tracking(config)  # the study's one parent run, for every phase's jobs
        path = parent_run_file(config)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(tracking.parent_run_id)
        log.info("study %s: parent run %s (%s)", config.study, tracking.parent_run_id, tracking.uri)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        end_run(config.logger.tracking_uri, parent_run_file(config).read_text().strip())
        if check_phase(config) != "train" and config.report.enabled:
            print(study_report(config, expected_runs(config)).summary())
