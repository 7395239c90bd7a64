"""The detect-track study's trackers: per seed and stream, four content-addressed stages.

Stages ``tracker_siamcar`` → ``tracker_gaussian`` → ``tracker_evidential`` → ``tracker_verify`` (artifacts,
like the detector's stages), each a :class:`uavfuse.stages.tracker.TrackerStage` fit that starts from the
previous stage's network. The first starts, by ``detect_track.backbone``, from the stream's
evidential-stage detector (``detector``: its P3 backbone, :func:`uavfuse.tracker.model.detector_tracker`)
or from SiamCAR's architecture (``resnet50``: :func:`uavfuse.tracker.model.siamcar_tracker`), loaded from
``detect_track.checkpoint`` when set (a local SiamCAR model or ResNet-50 file:
:mod:`uavfuse.tracker.checkpoint`; never downloaded). The network carries every head from the start
(:func:`tracker_network`); a head keeps its initialisation until its stage. Training data: template/search
pairs of the study's train split (:class:`uavfuse.tracker.pairs.TrackingPairs`, one per stage step and
batch item), frames read from a native-resolution :class:`~uavfuse.data.frame_cache.FrameCache` beside the
detector's (``data.cache_dir``; a folder in the stage's work folder when that is null), loaded by
``detect_track.pairs_workers`` processes.

Artifact key: the dataset's fingerprint, the modality, the seed, the backbone (and the checkpoint file's
sha256), the stage's settings and the pairs'; upstream: the previous stage, and the detector's weights
where the tracker is built on them. Payload ``weights.pt`` (the tracker's state_dict); meta ``result``:
``tracker`` (phase, modality, backbone), ``global_step``, ``train_seconds``.
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig
from torch.utils.data import DataLoader

from uavfuse.config import group_config
from uavfuse.data.datamodule import frame_cache_root
from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.fingerprint import dataset_fingerprint, file_digest
from uavfuse.data.frame_cache import FrameCache
from uavfuse.detector import YOLOv5
from uavfuse.errors import ConfigError
from uavfuse.stages.configs import TrackerStageConfig
from uavfuse.stages.progress import StageProgress
from uavfuse.stages.tracker import TrackerStage
from uavfuse.tracker.checkpoint import load_siamcar_checkpoint
from uavfuse.tracker.model import BACKBONES, SiamTracker
from uavfuse.tracker.pairs import TrackingPairs
from uavfuse.workflow.artifacts import Artifact, ArtifactStore
from uavfuse.workflow.networks import WEIGHTS_FILE, load_stage_model, tracker_network
from uavfuse.workflow.settings import parse_settings
from uavfuse.workflow.training import clean_checkpoints, resume_path, stage_trainer

TRACKER_STAGES = ("siamcar", "gaussian", "evidential", "verify")


def stage_config(detect_track: DictConfig, name: str) -> TrackerStageConfig:
    """The ``name`` stage's settings of a ``detect_track`` config node; a ConfigError names the stage."""
    try:
        return dataclasses.replace(group_config(detect_track, name, TrackerStageConfig), phase=name)
    except ConfigError as err:
        raise ConfigError(f"detect_track.{name}: {err}") from err


def check_architecture(detect_track: DictConfig) -> None:
    """Refuse an unknown ``backbone``, or a ``checkpoint`` it cannot take, before any work starts."""
    backbone, checkpoint = str(detect_track.backbone), detect_track.checkpoint
    if backbone not in BACKBONES:
        raise ConfigError(f"detect_track.backbone must be one of {BACKBONES}, got {backbone!r}")
    if checkpoint is not None and backbone != "resnet50":
        raise ConfigError(
            "detect_track.checkpoint holds SiamCAR's weights: it needs detect_track.backbone=resnet50"
        )
    if checkpoint is not None and not Path(checkpoint).expanduser().is_file():
        raise ConfigError(f"detect_track.checkpoint: {checkpoint}: no such file")


def stage_network(
    backbone: str, detector: YOLOv5, seed: int, previous: Artifact | None, checkpoint: str | None
) -> SiamTracker:
    """The network a stage starts from: ``previous`` stage's weights, else fresh heads (from
    ``checkpoint`` where given). Everything is seeded with ``seed`` first, so the fresh heads' draws and
    the training after them are the same in any process, whatever ran there before."""
    L.seed_everything(seed, verbose=False)
    net = tracker_network(backbone, detector)
    if previous is not None:
        net.load_state_dict(torch.load(previous.path / WEIGHTS_FILE, map_location="cpu", weights_only=True))
    elif checkpoint is not None:
        load_siamcar_checkpoint(net, checkpoint)
    return net


def _pairs(
    cfg: DictConfig, modality: str, seed: int, stage: TrackerStageConfig, workdir: Path, net: SiamTracker
) -> TrackingPairs:
    data = parse_settings(cfg).data
    root = Path(data.root).expanduser()
    cache = workdir / "frames" if data.cache_dir is None else frame_cache_root(data.cache_dir, root)
    dt = cfg.detect_track
    return TrackingPairs(
        AntiUAVDataset(root, "train"),
        modality,
        FrameCache(cache, data.jpeg_quality, None),
        length=stage.total_steps * stage.batch_size,
        gap=int(dt.pairs_gap),
        shift=float(dt.pairs_shift),
        scale=float(dt.pairs_scale),
        seed=seed,
        geometry=net.geometry,
    )


def train_trackers(
    cfg: DictConfig, modality: str, seed: int, detector: Artifact, store: ArtifactStore
) -> dict[str, Artifact]:
    """``modality``'s tracker stages for ``seed`` on ``detector`` (an evidential-stage artifact), built once
    and reused: ``{stage: Artifact}`` in :data:`TRACKER_STAGES` order."""
    settings = parse_settings(cfg)
    dt = cfg.detect_track
    check_architecture(dt)
    backbone, checkpoint = str(dt.backbone), dt.checkpoint
    architecture: dict[str, Any] = {"backbone": backbone}
    if backbone == "resnet50":  # built without the detector's weights: only its evidence activation counts
        model = detector.meta["result"]["model"]
        architecture["evidence_activation"] = model.get("evidence_activation", "relu")
        architecture["checkpoint"] = None if checkpoint is None else file_digest(checkpoint)
    pairs = {"gap": int(dt.pairs_gap), "shift": float(dt.pairs_shift), "scale": float(dt.pairs_scale)}
    out: dict[str, Artifact] = {}
    previous: Artifact | None = None
    for name in TRACKER_STAGES:
        stage = stage_config(dt, name)
        config = {
            "dataset": dataset_fingerprint(settings.data.root),
            "modality": modality,
            "seed": seed,
            "architecture": architecture,
            "stage": dataclasses.asdict(stage),
            "pairs": pairs,
        }

        def build(workdir: Path, stage=stage, previous=previous, name=name) -> dict[str, Any]:
            net = stage_network(backbone, load_stage_model(detector), seed, previous, checkpoint)
            module = TrackerStage(net, stage)
            trainer = stage_trainer(
                settings,
                workdir,
                max_steps=stage.total_steps,
                max_epochs=-1,
                logger=None,
                callbacks=[StageProgress(f"{modality} seed {seed}", f"tracker {name}")],
                validate=False,
                precision="32-true",
                progress_bar=False,
            )
            loader = DataLoader(
                _pairs(cfg, modality, seed, stage, workdir, net),
                batch_size=stage.batch_size,
                num_workers=int(dt.pairs_workers),
            )
            started = time.perf_counter()
            trainer.fit(module, train_dataloaders=loader, ckpt_path=resume_path(workdir), weights_only=True)
            torch.save(net.state_dict(), workdir / WEIGHTS_FILE)
            clean_checkpoints(workdir)
            shutil.rmtree(workdir / "frames", ignore_errors=True)  # a cache only when data.cache_dir is null
            return {
                "tracker": {"phase": name, "modality": modality, "backbone": backbone},
                "global_step": int(trainer.global_step),
                "train_seconds": time.perf_counter() - started,
            }

        keys = {"detector": detector.key} if backbone == "detector" else {}
        if previous is not None:
            keys["previous"] = previous.key
        previous, _ = store.get_or_build(f"tracker_{name}", config, build, upstream=keys)
        out[name] = previous
    return out
