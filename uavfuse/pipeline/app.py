"""Hydra tasks of the study commands (config ``conf/config.yaml``): ``run``, ``train``, ``infer``, ``report``.

``run`` is the main job: the dataset (generated when ``dataset.generate`` and missing), every seed's
stages and records, every evaluation as an MLflow child run of one parent, the efficiency benchmark,
and the report, whose detection table it prints together with where the rest is.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from uavfuse.data import AntiUAVDataset
from uavfuse.data.synth import generate_dataset
from uavfuse.data.synth.config import register_configs
from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evidential import ENCODINGS
from uavfuse.pipeline.artifacts import ArtifactStore
from uavfuse.pipeline.study import (
    Tracking,
    build_streams,
    eval_config,
    eval_jobs,
    open_tracking,
    run_study,
    stream_cfg,
    train_seed,
)
from uavfuse.pipeline.sweep import check_phase, in_multirun, parent_run_file
from uavfuse.pipeline.tracking import end_run
from uavfuse.pipeline.train import train_stream

log = logging.getLogger(__name__)
register_configs()


def ensure_dataset(cfg: DictConfig) -> Path:
    """The dataset root, generating the synthetic set first when ``dataset.generate`` (a no-op when the
    same synthetic config is already there). Real data must exist: a clear error names the root."""
    root = Path(cfg.data.root).expanduser()
    if cfg.dataset.generate:
        generate_dataset(cfg.dataset.synth, root, num_workers=int(cfg.data.num_workers) or 1)
    for split in ("train", "val", "test"):
        try:
            AntiUAVDataset(root, split)
        except DatasetError as err:
            raise DatasetError(f"data.root={root}: no usable {split} split ({err})") from err
    return root


def expected_runs(cfg: DictConfig) -> list[dict[str, object]]:
    """The identity tags of every evaluation the experiment declares (for the report's missing-run check)."""
    ev = eval_config(cfg)
    return [{**job.tags, "theta_cls": str(ev.theta_cls)} for job in eval_jobs(cfg.seeds, ev)]


def build_study_report(cfg: DictConfig, expected: list[dict[str, object]] | None = None):
    """``reports/<study>/`` from the study's MLflow runs (``expected``: default the config's jobs)."""
    from uavfuse.report import build_report

    return build_report(
        cfg.logger.tracking_uri,
        cfg.study,
        out_dir=Path(cfg.paths.reports) / cfg.study,
        expected=expected if expected is not None else expected_runs(cfg),
    )


def print_summary(report) -> None:
    detection = report.out_dir / "tables" / "tab1_detection.md"
    if detection.is_file():
        print(detection.read_text())
    print(f"\nfull report: {report.report}")
    print("browse every run: make ui   (MLflow UI on http://127.0.0.1:5000)")
    if len(report.missing):
        print(f"warning: {len(report.missing)} expected runs are missing or failed (see {report.report})")


def bench_study(cfg: DictConfig, tracking: Tracking) -> str:
    """Time every method end to end with the first seed's trained streams; logs a ``kind=bench`` run."""
    from uavfuse.pipeline.bench import log_bench, run_bench

    store = ArtifactStore(cfg.paths.artifacts)
    seed = int(cfg.seeds[0])
    models = {m: train_stream(stream_cfg(cfg, m), m, seed, store)["evidential"] for m in cfg.modalities}
    gate = train_seed(cfg, seed, store, gate_encodings=["vacuous"]).gate("vacuous")
    result = run_bench(
        models,
        cfg.data.root,
        split=cfg.bench.split,
        img_size=OmegaConf.to_container(cfg.img_size, resolve=True),
        device="cuda" if cfg.trainer.accelerator == "gpu" else "cpu",
        batch_size=int(cfg.bench.batch_size),
        warmup=int(cfg.bench.warmup),
        repeats=int(cfg.bench.repeats),
        methods=eval_config(cfg).methods,
        gate=gate,
    )
    print(result.table.to_string())
    return log_bench(result, tracking.uri, tracking.experiment_id, tracking.parent_run_id, {"seed": seed})


def bench(cfg: DictConfig) -> None:
    """``uavfuse bench``: the efficiency run alone (trains what is missing), then the report."""
    ensure_dataset(cfg)
    tracking = open_tracking(cfg)
    failed = True
    try:
        bench_study(cfg, tracking)
        failed = False
    finally:
        end_run(tracking.uri, tracking.parent_run_id, failed=failed)


def run(cfg: DictConfig) -> None:
    """The main job (``uavfuse run`` / ``make run``); under ``-m`` one sweep job (no bench, no report:
    the sweep's callback reports once at the end)."""
    phase = check_phase(cfg)
    store = ArtifactStore(cfg.paths.artifacts, read_only=phase == "eval")
    if in_multirun():
        parent = parent_run_file().read_text().strip()
        run_study(cfg, store, replace(open_tracking(cfg, parent=False), parent_run_id=parent))
        return
    ensure_dataset(cfg)
    tracking = open_tracking(cfg)
    try:
        run_study(cfg, store, tracking)
    except BaseException:
        end_run(tracking.uri, tracking.parent_run_id, failed=True)
        raise
    end_run(tracking.uri, tracking.parent_run_id)
    if cfg.bench.enabled:
        bench_study(cfg, tracking)
    if cfg.report.enabled:
        print_summary(build_study_report(cfg))


def train(cfg: DictConfig) -> None:
    """Train (or reuse) both streams' stages and a gate per encoding for every seed; no evaluation."""
    ensure_dataset(cfg)
    store = ArtifactStore(cfg.paths.artifacts)
    open_tracking(cfg, parent=False)
    build_streams(cfg, store)
    for seed in cfg.seeds:
        art = train_seed(cfg, int(seed), store, gate_encodings=ENCODINGS)
        for encoding, gate in art.gates.items():
            print(f"seed {seed}: gate ({encoding}) {gate.path}")


def infer(cfg: DictConfig) -> None:
    """Per-frame records of both streams on train/val/test for every seed (trains what is missing)."""
    ensure_dataset(cfg)
    store = ArtifactStore(cfg.paths.artifacts)
    open_tracking(cfg, parent=False)
    build_streams(cfg, store)
    for seed in cfg.seeds:
        art = train_seed(cfg, int(seed), store)
        for split, streams in art.records.items():
            for modality, artifact in streams.items():
                print(f"seed {seed} {split:5s} {modality:9s} {artifact.path / 'records.parquet'}")


def report(cfg: DictConfig) -> None:
    """Rebuild ``reports/<study>/`` from MLflow alone, stating which expected runs are missing or failed."""
    if not cfg.logger.tracking_uri:
        raise ConfigError("logger.tracking_uri is empty: the report needs the study's MLflow database")
    print_summary(build_study_report(cfg))
