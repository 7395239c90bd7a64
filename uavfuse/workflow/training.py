"""Training driver: a stream's stages baseline → gaussian → evidential, and the gate, as artifacts.

Config (an OmegaConf node or mapping with these groups; each is validated against its dataclass, so an
unknown key or a wrong type fails):

- ``data``: :class:`uavfuse.data.stream_config.StreamDataConfig` (``modality`` and ``seed`` are set per
  call; ``batch_size`` per stage);
- ``model``, ``train``, ``trainer``, ``logger``: :class:`uavfuse.config.ModelConfig`, ``TrainConfig`` (one
  sub-config per stage, plus ``precision``), ``TrainerConfig`` (hardware, progress, checkpoint cadence,
  profiler) and ``LoggerConfig`` (MLflow; every stage is one run, ``kind=train``).

Artifact keys (:class:`~uavfuse.workflow.artifacts.ArtifactStore`): stage name + the resolved config the
stage depends on — the dataset's content fingerprint (never its path) and the data settings that shape
training batches (all but :data:`DATA_NOT_IN_KEY`: loader plumbing and the evaluation splits), the
model settings (initial weights by their digest) (not the inference threshold), that
stage's train settings (not the validation cadence), ``precision`` as resolved (``auto`` becomes the
value this machine trains with, :func:`train_precision`, so machines with and without bf16 units never
share a stage), the seed — + the upstream artifact key + the package version. A finished artifact is
reused, never retrained. A stage killed mid-way resumes from ``<workdir>/last.ckpt`` (saved every
``trainer.checkpoint_every_n_steps`` optimizer steps) in the same MLflow run, to the weights an
uninterrupted run reaches (the loader resumes mid-epoch).

Payload of a detector-stage artifact: ``weights.pt``, the EMA state_dict (load with
``torch.load(path, weights_only=True)`` or :func:`uavfuse.workflow.networks.load_stage_model`); meta
``result``: ``model`` (the ``YOLOv5`` constructor kwargs, anchors in pixels included), ``global_step``,
``steps_per_epoch``, ``val_ap50`` (final EMA weights), ``precision``, ``train_images_per_s``,
``train_seconds``, ``mlflow_run_id`` (whose run is tagged ``precision`` too).
Anchors: ``model.anchors`` = ``default`` (YOLOv5's), ``auto`` (k-means refit on the training split's
boxes in input pixels, done in the baseline stage and inherited downstream) or explicit ``[L][A][2]``
pixels.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import MLFlowLogger
from omegaconf import DictConfig
from torch.utils.data import TensorDataset

from uavfuse.config import ModelConfig
from uavfuse.console import interactive
from uavfuse.data.datamodule import StreamDataModule, shard_size
from uavfuse.data.fingerprint import dataset_fingerprint, file_digest
from uavfuse.data.stream_config import StreamDataConfig
from uavfuse.detector import YOLOv5, fit_anchors, resolve_device
from uavfuse.detector.precision import AUTO, Precision, resolve_precision
from uavfuse.errors import ConfigError
from uavfuse.evidential import ENCODINGS
from uavfuse.fusion.methods import gate_inputs
from uavfuse.records.paired import pair_records
from uavfuse.records.schema import read_records
from uavfuse.stages.baseline import BaselineStage, DetectorStageConfig
from uavfuse.stages.common import steps_per_epoch
from uavfuse.stages.evidential import EvidentialStage
from uavfuse.stages.gate import (
    IR,
    RGB,
    GateStage,
    gate_bce,
    gate_loader,
)
from uavfuse.stages.gaussian import GaussianStage
from uavfuse.stages.progress import StageProgress
from uavfuse.workflow.artifacts import Artifact, ArtifactStore, artifact_key
from uavfuse.workflow.mlflow_runs import default_tracking_uri, git_sha, log_params
from uavfuse.workflow.networks import STAGE_HEADS, WEIGHTS_FILE, baseline_model, load_stage_model
from uavfuse.workflow.settings import Settings, parse_settings

LAST_CKPT = "last.ckpt"
RUN_ID_FILE = "mlflow_run_id.txt"
STREAM_STAGES = ("baseline", "gaussian", "evidential")
# Data settings that only move bytes around or pick evaluation splits; they do not change what a stage learns.
DATA_NOT_IN_KEY = ("num_workers", "pin_memory", "persistent_workers", "cache_dir", "val_split", "test_split")
# Stage settings that only change what is logged.
TRAIN_NOT_IN_KEY = ("val_every_steps", "validate")


def probe_network(
    settings: Settings, modality: str, stage: str = "baseline", batch: int = 2
) -> tuple[YOLOv5, torch.Tensor]:
    """A fresh network of detector stage ``stage`` (its heads, :data:`STAGE_HEADS`; default anchors, no
    initial weights) in train mode and ``batch`` random images at ``modality``'s training input size,
    both channels-last: what the precision measurement and the sweep plan's throughput measurement run."""
    net = baseline_model(dataclasses.replace(settings.model, init_from=None), None, **STAGE_HEADS[stage])
    size = StreamDataModule(stream_data(settings, modality, 0, batch)).train_size
    images = torch.rand(batch, 3, *size).contiguous(memory_format=torch.channels_last)
    return net.to(memory_format=torch.channels_last).train(), images


def train_precision(settings: Settings, modality: str, device_type: str | None = None) -> Precision:
    """``train.precision`` with ``auto`` resolved (:func:`~uavfuse.detector.precision.resolve_precision`,
    once per process) for ``device_type`` (None: that of ``trainer.accelerator``); its CPU measurement
    runs :func:`probe_network`'s baseline on two images."""
    setting = settings.train.precision
    if setting == AUTO and device_type is None:  # explicit: no device needed
        device_type = _device(settings).type
    return resolve_precision(setting, device_type, lambda: probe_network(settings, modality))


def _device(settings: Settings) -> torch.device:
    """The device of ``trainer.accelerator`` (a ConfigError naming it when it asks for a missing GPU)."""
    try:
        return resolve_device(settings.trainer.accelerator)
    except ConfigError as err:
        raise ConfigError(f"trainer.accelerator={settings.trainer.accelerator}: {err}") from err


def stream_data(settings: Settings, modality: str, seed: int, batch_size: int) -> StreamDataConfig:
    """The data config of one stream and stage: ``modality``, ``seed`` and ``batch_size`` set."""
    return dataclasses.replace(settings.data, modality=modality, seed=seed, batch_size=batch_size)


def data_key(data: StreamDataConfig) -> dict[str, Any]:
    """The data settings that enter an artifact key: the dataset by its content fingerprint, never its
    path (so a moved checkout or data mounted elsewhere keeps every key); :data:`DATA_NOT_IN_KEY`
    dropped."""
    out = {k: v for k, v in dataclasses.asdict(data).items() if k not in DATA_NOT_IN_KEY}
    del out["root"]
    out["dataset"] = dataset_fingerprint(data.root)
    return out


def model_key(model: ModelConfig) -> dict[str, Any]:
    """Model settings that shape training (the inference threshold is not one of them)."""
    out = dataclasses.asdict(model)
    del out["conf_thres"]
    if out["init_from"] is not None:
        out["init_from"] = file_digest(out["init_from"])
    return out


def _stage_config(settings: Settings, stage: str, modality: str, seed: int) -> dict[str, Any]:
    stage_cfg = getattr(settings.train, stage)
    return {
        "data": data_key(stream_data(settings, modality, seed, stage_cfg.batch_size)),
        "model": model_key(settings.model),
        "train": {k: v for k, v in dataclasses.asdict(stage_cfg).items() if k not in TRAIN_NOT_IN_KEY},
        "precision": settings.train.precision,
        "seed": seed,
    }


# --- models --------------------------------------------------------------------------------------------
def resolve_anchors(model: ModelConfig, datamodule: StreamDataModule, seed: int) -> Any:
    """Anchor pixels [L][A][2] for ``YOLOv5(anchors=...)``: None (defaults), the k-means refit or the list."""
    spec = model.anchors
    if spec == "default" or spec is None:
        return None
    if spec == "auto":
        wh = datamodule.train_box_wh()
        return fit_anchors(wh, len(model.levels), model.anchors_per_level, seed=seed).tolist()
    if isinstance(spec, str):
        raise ConfigError(f"model.anchors must be 'default', 'auto' or [L][A][2] pixels, got {spec!r}")
    return [[list(map(float, pair)) for pair in level] for level in spec]


# --- Lightning plumbing --------------------------------------------------------------------------------
class _Throughput(Callback):
    """Training images per second over the training batches (validation excluded), for the stage
    artifact's meta (``train_images_per_s``). Hand-written because Lightning's ``ThroughputMonitor``
    only logs its numbers to the logger and keeps the measurement private."""

    def __init__(self) -> None:
        self.images = 0
        self.seconds = 0.0
        self._start = 0.0

    def on_train_batch_start(
        self, trainer: L.Trainer, module: L.LightningModule, batch: Any, idx: int
    ) -> None:
        self._start = time.perf_counter()

    def on_train_batch_end(
        self, trainer: L.Trainer, module: L.LightningModule, out: Any, batch: Any, idx: int
    ) -> None:
        self.seconds += time.perf_counter() - self._start
        self.images += int(batch["images"].shape[0])

    @property
    def rate(self) -> float:
        return self.images / self.seconds if self.seconds > 0 else float("nan")


def stage_logger(
    settings: Settings, workdir: Path, run_name: str, tags: Mapping[str, Any], params: Mapping[str, Any]
) -> MLFlowLogger | None:
    """An MLflow logger for this stage; the run id is kept in ``workdir`` so a resumed stage continues it."""
    if not settings.logger.enabled:
        return None
    run_file = workdir / RUN_ID_FILE
    run_id = run_file.read_text().strip() if run_file.is_file() else None
    tracking_uri = settings.logger.tracking_uri or default_tracking_uri()
    logger = MLFlowLogger(
        experiment_name=settings.logger.experiment_name,
        tracking_uri=tracking_uri,
        run_name=run_name,
        tags={
            **settings.logger.tags,
            "kind": "train",
            "git_sha": git_sha(),
            **{k: str(v) for k, v in tags.items()},
        },
        run_id=run_id,
    )
    if run_id is None:
        run_file.write_text(logger.run_id)
        log_params(tracking_uri, logger.run_id, params)
    return logger


def stage_strategy(strategy: str, module: BaselineStage) -> str:
    """``strategy`` for ``module``'s trainer: plain ``ddp`` gains unused-parameter detection for a stage
    with steps that leave parameters without a gradient (:attr:`BaselineStage.ddp_finds_unused`)."""
    return "ddp_find_unused_parameters_true" if strategy == "ddp" and module.ddp_finds_unused else strategy


def stage_trainer(
    settings: Settings,
    workdir: Path,
    *,
    max_steps: int,
    max_epochs: int,
    logger: MLFlowLogger | None,
    callbacks: Sequence[Callback],
    accumulate: int = 1,
    grad_clip: float | None = None,
    val_every_steps: int | None = None,
    validate: bool = True,
    precision: str | None = None,
    progress_bar: bool = True,
    strategy: str | None = None,
) -> L.Trainer:
    """Lightning Trainer of one stage (a ConfigError, not Lightning's traceback, when ``trainer.accelerator``
    asks for a GPU that is not there): periodic ``last.ckpt`` in ``workdir``, no sanity validation;
    ``precision`` / ``strategy`` None = ``train.precision`` / ``trainer.strategy``. Lightning's bar only
    where ``progress_bar`` and ``trainer.progress_bar`` allow it, in a single interactive process
    (``uavfuse.console.interactive``)."""
    if settings.trainer.accelerator != "auto":
        _device(settings)
    hw = settings.trainer
    checkpoint = ModelCheckpoint(
        dirpath=workdir,
        save_last=True,
        save_top_k=0,
        every_n_train_steps=hw.checkpoint_every_n_steps,
        enable_version_counter=False,
    )
    val = {}
    if not validate:
        val = {"limit_val_batches": 0}
    elif val_every_steps is not None:
        val = {"val_check_interval": val_every_steps * accumulate, "check_val_every_n_epoch": None}
    return L.Trainer(
        accelerator=hw.accelerator,
        devices=hw.devices,
        strategy=hw.strategy if strategy is None else strategy,
        precision=settings.train.precision if precision is None else precision,
        max_steps=max_steps,
        max_epochs=max_epochs,
        accumulate_grad_batches=accumulate,
        use_distributed_sampler=False,  # the training sampler shards itself (SeededSampler); val is whole
        gradient_clip_val=grad_clip,
        logger=logger if logger is not None else False,
        callbacks=[checkpoint, *([LearningRateMonitor("step")] if logger is not None else []), *callbacks],
        enable_progress_bar=progress_bar and hw.progress_bar and interactive(),
        enable_model_summary=False,
        log_every_n_steps=hw.log_every_n_steps,
        num_sanity_val_steps=0,
        profiler=hw.profiler,
        default_root_dir=workdir,
        **val,
    )


def resume_path(workdir: Path) -> Path | None:
    path = workdir / LAST_CKPT
    return path if path.is_file() else None


def clean_checkpoints(workdir: Path) -> None:
    for ckpt in workdir.glob("*.ckpt"):
        ckpt.unlink()


# --- detector stages -----------------------------------------------------------------------------------
STAGE_CLASSES: dict[str, type[BaselineStage]] = {
    "baseline": BaselineStage,
    "gaussian": GaussianStage,
    "evidential": EvidentialStage,
}


def _fit_detector_stage(
    stage: str,
    settings: Settings,
    modality: str,
    seed: int,
    workdir: Path,
    key: str,
    upstream: Artifact | None,
    callbacks: Sequence[Callback],
) -> dict[str, Any]:
    stage_cfg: DetectorStageConfig = getattr(settings.train, stage)
    datamodule = StreamDataModule(stream_data(settings, modality, seed, stage_cfg.batch_size))
    datamodule.setup("fit")
    L.seed_everything(seed, workers=True, verbose=False)
    if upstream is None:
        model = baseline_model(settings.model, resolve_anchors(settings.model, datamodule, seed))
    else:
        model = load_stage_model(upstream, **STAGE_HEADS[stage])
    samples = shard_size(len(datamodule.train_set), settings.trainer.devices)  # per DDP process
    per_epoch = steps_per_epoch(samples, stage_cfg.batch_size, stage_cfg.accumulate)
    module = STAGE_CLASSES[stage](
        model, stage_cfg, steps_per_epoch=per_epoch, conf_thres=settings.model.conf_thres, seed=seed
    )
    config = _stage_config(settings, stage, modality, seed)
    precision = settings.train.precision
    tags = {"seed": seed, "modality": modality, "stage": stage, "artifact_key": key, "precision": precision}
    logger = stage_logger(settings, workdir, f"{modality}-{stage}-seed{seed}", tags, config)
    throughput = _Throughput()
    trainer = stage_trainer(
        settings,
        workdir,
        max_steps=module.total_steps,
        max_epochs=-1,
        logger=logger,
        callbacks=[throughput, StageProgress(f"{modality} seed {seed}", stage), *callbacks],
        accumulate=stage_cfg.accumulate,
        grad_clip=stage_cfg.grad_clip,
        val_every_steps=stage_cfg.val_every_steps,
        validate=stage_cfg.validate,
        strategy=stage_strategy(settings.trainer.strategy, module),
    )
    started = time.perf_counter()
    trainer.fit(module, datamodule=datamodule, ckpt_path=resume_path(workdir), weights_only=True)
    seconds = time.perf_counter() - started
    if stage_cfg.validate and module.last_val_step != trainer.global_step:
        trainer.validate(module, datamodule=datamodule, verbose=False)
    torch.save(module.ema.module.state_dict(), workdir / WEIGHTS_FILE)
    clean_checkpoints(workdir)
    return {
        "model": module.ema.module.config,
        "weights": WEIGHTS_FILE,
        "global_step": int(trainer.global_step),
        "total_steps": int(module.total_steps),
        "steps_per_epoch": per_epoch,
        "val_ap50": module.last_val_ap50,
        "precision": precision,
        "accelerator": settings.trainer.accelerator,
        "git_sha": git_sha(),
        "train_images_per_s": throughput.rate,
        "train_seconds": seconds,
        "mlflow_run_id": None if logger is None else logger.run_id,
    }


def train_stream(
    cfg: DictConfig | Mapping[str, Any] | Settings,
    modality: str,
    seed: int,
    store: ArtifactStore,
    *,
    callbacks: Sequence[Callback] = (),
) -> dict[str, Artifact]:
    """Train (or reuse) ``modality``'s baseline → gaussian → evidential artifacts for ``seed``.

    Returns ``{stage: Artifact}`` in stage order. ``callbacks`` are added to every stage's Trainer.
    """
    settings = parse_settings(cfg)
    train = dataclasses.replace(settings.train, precision=train_precision(settings, modality).value)
    settings = dataclasses.replace(settings, train=train)
    out: dict[str, Artifact] = {}
    upstream: Artifact | None = None
    for stage in STREAM_STAGES:
        config = _stage_config(settings, stage, modality, seed)
        up = {} if upstream is None else {upstream.stage: upstream.key}
        key = artifact_key(stage, config, up)

        def build(
            workdir: Path, stage: str = stage, key: str = key, parent: Artifact | None = upstream
        ) -> dict:
            return _fit_detector_stage(stage, settings, modality, seed, workdir, key, parent, callbacks)

        artifact, _ = store.get_or_build(stage, config, build, upstream=up)
        out[stage] = artifact
        upstream = artifact
    return out


# --- gate ----------------------------------------------------------------------------------------------
def _fit_gate(
    settings: Settings,
    seed: int,
    records: Mapping[str, Artifact],
    encoding: str,
    workdir: Path,
    key: str,
    callbacks: Sequence[Callback],
) -> dict[str, Any]:
    gate_cfg = settings.train.gate
    paired = pair_records({RGB: read_records(records[RGB].path), IR: read_records(records[IR].path)})
    data = TensorDataset(*gate_inputs(paired, encoding))
    L.seed_everything(seed, workers=True, verbose=False)
    module = GateStage(gate_cfg)
    initial = float(gate_bce(module.gate, *data.tensors).detach())
    tags = {"seed": seed, "stage": "gate", "encoding": encoding, "artifact_key": key}
    config = {"train": dataclasses.asdict(gate_cfg), "seed": seed, "encoding": encoding}
    logger = stage_logger(settings, workdir, f"gate-{encoding}-seed{seed}", tags, config)
    trainer = stage_trainer(
        settings,
        workdir,
        max_steps=-1,
        max_epochs=gate_cfg.epochs,
        logger=logger,
        callbacks=[StageProgress(f"seed {seed}", f"gate {encoding}"), *callbacks],
        validate=False,
        precision="32-true",  # a 97-parameter MLP: no reason for reduced precision
        progress_bar=False,  # a few seconds: the start and final lines say enough
    )
    trainer.fit(
        module,
        train_dataloaders=gate_loader(data, gate_cfg, seed),
        ckpt_path=resume_path(workdir),
        weights_only=True,
    )
    final = float(gate_bce(module.gate, *data.tensors).detach())
    torch.save(module.gate.state_dict(), workdir / WEIGHTS_FILE)
    clean_checkpoints(workdir)
    return {
        "gate": {"num_classes": 2, "hidden": gate_cfg.hidden},
        "weights": WEIGHTS_FILE,
        "frames": paired.num_frames,
        "bce_initial": initial,
        "bce_final": final,
        "mlflow_run_id": None if logger is None else logger.run_id,
    }


def train_gate(
    cfg: DictConfig | Mapping[str, Any],
    seed: int,
    records: Mapping[str, Artifact],
    store: ArtifactStore,
    *,
    encoding: str = "vacuous",
    callbacks: Sequence[Callback] = (),
) -> Artifact:
    """Train (or reuse) the gate on the train-split record artifacts ``{"visible": ..., "infrared": ...}``,
    from the streams' beliefs under ``encoding`` (the gate is applied under that encoding only; the
    encoding is part of the artifact key).

    Payload ``weights.pt`` (GateMLP state_dict; meta ``result.gate`` = its constructor kwargs).
    """
    missing = [m for m in (RGB, IR) if m not in records]
    if missing:
        raise ConfigError(f"train_gate needs train-split records of {RGB} and {IR}; missing {missing}")
    for modality in (RGB, IR):
        meta = records[modality].meta["config"]
        if meta.get("split") != "train" or meta.get("modality") != modality:
            raise ConfigError(
                f"{records[modality].path}: gate records for {modality!r} must be that stream's train split, "
                f"got modality {meta.get('modality')!r}, split {meta.get('split')!r}"
            )
    settings = parse_settings(cfg)
    if encoding not in ENCODINGS:
        raise ConfigError(f"unknown opinion encoding {encoding!r} for the gate; expected one of {ENCODINGS}")
    config = {"train": dataclasses.asdict(settings.train.gate), "seed": seed, "encoding": encoding}
    up = {f"records_{m}": records[m].key for m in (RGB, IR)}
    key = artifact_key("gate", config, up)
    artifact, _ = store.get_or_build(
        "gate",
        config,
        lambda workdir: _fit_gate(settings, seed, records, encoding, workdir, key, callbacks),
        upstream=up,
    )
    return artifact
