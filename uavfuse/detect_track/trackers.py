"""The detect-track study's trackers: per seed and stream, four content-addressed stages on its detector.

Stages ``tracker_siamcar`` → ``tracker_gaussian`` → ``tracker_evidential`` → ``tracker_verify`` (artifacts,
like the detector's stages), each a :class:`uavfuse.stages.tracker.TrackerStage` fit that starts from the
previous stage's network; the first starts from the stream's evidential-stage detector (its P3 backbone,
frozen: :func:`uavfuse.tracker.model.detector_backbone`). The network carries every head from the start
(:func:`tracker_network`); a head keeps its initialisation until its stage. Training data: template/search
pairs of the study's train split (:class:`uavfuse.tracker.pairs.TrackingPairs`, ``max_steps × batch_size``
of them), frames read from a native-resolution :class:`~uavfuse.data.frame_cache.FrameCache` beside the
detector's (``data.cache_dir``; a folder in the stage's work folder when that is null).

Artifact key: the dataset's fingerprint, the modality, the seed, the stage's settings and the pairs'
settings; upstream: the detector's weights and the previous stage. Payload ``weights.pt`` (the tracker's
state_dict); meta ``result``: ``tracker`` (the constructor flags), ``global_step``, ``train_seconds``.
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

from uavfuse.data.datamodule import frame_cache_root
from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.fingerprint import dataset_fingerprint
from uavfuse.data.frame_cache import FrameCache
from uavfuse.detector import YOLOv5
from uavfuse.stages.progress import StageProgress
from uavfuse.stages.tracker import TrackerStage, TrackerStageConfig
from uavfuse.study.artifacts import Artifact, ArtifactStore
from uavfuse.study.training import (
    WEIGHTS_FILE,
    clean_checkpoints,
    load_stage_model,
    parse_settings,
    resume_path,
    stage_trainer,
)
from uavfuse.tracker.model import SiamTracker, detector_backbone
from uavfuse.tracker.pairs import TrackingPairs

TRACKER_STAGES = ("siamcar", "gaussian", "evidential", "verify")


def tracker_network(detector: YOLOv5) -> SiamTracker:
    """A fresh tracker with every head on a copy of ``detector``'s P3 backbone."""
    activation = detector.config.get("evidence_activation", "relu")
    return SiamTracker(
        detector_backbone(detector),
        gaussian=True,
        evidential=True,
        verification=True,
        evidence_activation=activation,
    )


def load_tracker(artifact: Artifact, detector: Artifact) -> SiamTracker:
    """The tracker of a tracker-stage artifact (its detector's architecture, the artifact's weights)."""
    net = tracker_network(load_stage_model(detector))
    net.load_state_dict(torch.load(artifact.path / WEIGHTS_FILE, map_location="cpu", weights_only=True))
    return net.eval()


def _pairs(
    cfg: DictConfig, modality: str, seed: int, stage: TrackerStageConfig, workdir: Path
) -> TrackingPairs:
    data = parse_settings(cfg).data
    root = Path(data.root).expanduser()
    cache = workdir / "frames" if data.cache_dir is None else frame_cache_root(data.cache_dir, root)
    dt = cfg.detect_track
    return TrackingPairs(
        AntiUAVDataset(root, "train"),
        modality,
        FrameCache(cache, data.jpeg_quality, None),
        length=stage.max_steps * stage.batch_size,
        gap=int(dt.pairs_gap),
        shift=float(dt.pairs_shift),
        scale=float(dt.pairs_scale),
        seed=seed,
    )


def train_trackers(
    cfg: DictConfig, modality: str, seed: int, detector: Artifact, store: ArtifactStore
) -> dict[str, Artifact]:
    """``modality``'s tracker stages for ``seed`` on ``detector`` (an evidential-stage artifact), built once
    and reused: ``{stage: Artifact}`` in :data:`TRACKER_STAGES` order."""
    settings = parse_settings(cfg)
    dt = cfg.detect_track
    pairs = {"gap": int(dt.pairs_gap), "shift": float(dt.pairs_shift), "scale": float(dt.pairs_scale)}
    out: dict[str, Artifact] = {}
    upstream = detector
    for name in TRACKER_STAGES:
        stage = TrackerStageConfig(**{**dict(dt[name]), "phase": name})
        config = {
            "dataset": dataset_fingerprint(settings.data.root),
            "modality": modality,
            "seed": seed,
            "stage": dataclasses.asdict(stage),
            "pairs": pairs,
        }
        previous = upstream

        def build(workdir: Path, stage=stage, previous=previous, name=name) -> dict[str, Any]:
            net = tracker_network(load_stage_model(detector))
            if previous is not detector:
                net.load_state_dict(
                    torch.load(previous.path / WEIGHTS_FILE, map_location="cpu", weights_only=True)
                )
            L.seed_everything(seed, verbose=False)
            module = TrackerStage(net, stage)
            trainer = stage_trainer(
                settings,
                workdir,
                max_steps=stage.max_steps,
                max_epochs=-1,
                logger=None,
                callbacks=[StageProgress(f"{modality} seed {seed}", f"tracker {name}")],
                validate=False,
                precision="32-true",
                progress_bar=False,
            )
            loader = DataLoader(_pairs(cfg, modality, seed, stage, workdir), batch_size=stage.batch_size)
            started = time.perf_counter()
            trainer.fit(module, train_dataloaders=loader, ckpt_path=resume_path(workdir), weights_only=True)
            torch.save(net.state_dict(), workdir / WEIGHTS_FILE)
            clean_checkpoints(workdir)
            shutil.rmtree(workdir / "frames", ignore_errors=True)  # a cache only when data.cache_dir is null
            return {
                "tracker": {"phase": name, "modality": modality},
                "global_step": int(trainer.global_step),
                "train_seconds": time.perf_counter() - started,
            }

        keys = (
            {"detector": detector.key}
            if previous is detector
            else {"detector": detector.key, "previous": previous.key}
        )
        upstream, _ = store.get_or_build(f"tracker_{name}", config, build, upstream=keys)
        out[name] = upstream
    return out
