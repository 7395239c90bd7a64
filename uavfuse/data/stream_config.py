"""What one stream trains on: ``StreamDataConfig`` (the ``data`` group of a study) and its validation.

Kept apart from :mod:`uavfuse.data.datamodule` (the Lightning data module that reads it) so that a study's
config composes, and ``uavfuse detect`` starts, without importing the training framework.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from uavfuse.data.augment import AugmentParams
from uavfuse.data.stream import resolve_img_size
from uavfuse.errors import ConfigError
from uavfuse.names import MODALITIES


@dataclass(kw_only=True)
class StreamDataConfig(AugmentParams):
    """Data of one modality's training stage (Hydra structured config; defaults = the study's); the
    augmentation keys come from :class:`~uavfuse.data.augment.AugmentParams`."""

    root: str
    """Dataset root in the Anti-UAV layout (``<root>/{train,val,test}/<sequence>/``); required."""
    modality: str = "infrared"
    """Stream to load: "infrared" or "visible"."""
    img_size: list[int] | None = None
    """Network input [H, W]; None = the modality default (infrared [512, 640], visible [640, 640])."""
    train_split: str = "train"
    """Split used by ``train_dataloader``."""
    val_split: str = "val"
    """Split used by ``val_dataloader``."""
    test_split: str = "test"
    """Split used by ``test_dataloader``."""
    batch_size: int = 64
    """Frames per batch (train, val and test)."""
    num_workers: int = 2
    """DataLoader worker processes (0 = load in the main process)."""
    pin_memory: bool = True
    """Pin batches in page-locked memory; takes effect only when CUDA is available."""
    persistent_workers: bool = True
    """Keep workers alive between epochs; takes effect only when num_workers > 0."""
    seed: int = 0
    """Seed of the shuffling order and of every sample's augmentation."""
    frame_stride: int = 1
    """Use every k-th paired frame of each sequence (train, val and test)."""
    max_frames_per_sequence: int | None = None
    """At most this many of the strided frames per sequence, evenly spaced; None = all."""
    cache_dir: str | None = "~/.cache/uavfuse/frames"
    """Folder of the JPEG frame cache (one sub-folder per dataset root); None = decode per access."""
    jpeg_quality: int = 95
    """JPEG quality of the frame cache."""

    def __post_init__(self) -> None:
        if self.modality not in MODALITIES:
            raise ConfigError(f"data.modality must be one of {MODALITIES}, got {self.modality!r}")
        resolve_img_size(self.modality, self.img_size)
        ints = {"batch_size": 1, "frame_stride": 1, "num_workers": 0, "seed": 0, "jpeg_quality": 0}
        for name, low in ints.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"data.{name} must be an int >= {low}, got {value!r}")
        for name in ("train_crop", "max_frames_per_sequence"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ConfigError(f"data.{name} must be None or an int >= 1, got {value!r}")
        for name in (
            "hsv_h",
            "hsv_s",
            "hsv_v",
            "translate",
            "fliplr",
            "crop_target_prob",
            "crop_hard_prob",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"data.{name} must lie in [0, 1], got {getattr(self, name)!r}")
        if not 0.0 <= self.min_box_area_frac <= 1.0:
            raise ConfigError(f"data.min_box_area_frac must lie in [0, 1], got {self.min_box_area_frac!r}")
        if not 0.0 <= self.scale < 1.0:
            raise ConfigError(f"data.scale must lie in [0, 1), got {self.scale!r}")
        if self.jpeg_quality > 100:
            raise ConfigError(f"data.jpeg_quality must lie in [0, 100], got {self.jpeg_quality!r}")
        if self.min_box_side < 0:
            raise ConfigError(f"data.min_box_side must be >= 0, got {self.min_box_side!r}")


def as_stream_config(config: StreamDataConfig | DictConfig | Mapping[str, Any]) -> StreamDataConfig:
    """A validated ``StreamDataConfig`` from itself, an OmegaConf node or a plain mapping."""
    if isinstance(config, StreamDataConfig):
        return dataclasses.replace(config)  # re-runs validation
    if isinstance(config, DictConfig):
        try:
            config = OmegaConf.to_container(config, resolve=True, throw_on_missing=True)
        except OmegaConfBaseException as exc:
            raise ConfigError(f"data config cannot be resolved: {exc}") from exc
    if not isinstance(config, Mapping):
        raise ConfigError(f"data config must be a mapping or StreamDataConfig, got {type(config).__name__}")
    known = {f.name for f in dataclasses.fields(StreamDataConfig)}
    unknown = sorted(set(config) - known)
    if unknown:
        raise ConfigError(f"unknown data config keys {unknown}; known: {sorted(known)}")
    return StreamDataConfig(**config)
