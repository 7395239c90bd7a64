"""A config's validated groups (``data``, ``model``, ``train``, ``trainer``, ``logger``): what training,
inference and the studies read, parsed once. Kept apart from :mod:`uavfuse.workflow.training` so that an
inference path (records, the robustness passes) never imports Lightning.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uavfuse.config import LoggerConfig, ModelConfig, TrainConfig, TrainerConfig, group_config
from uavfuse.data.stream_config import StreamDataConfig, as_stream_config
from uavfuse.errors import ConfigError


@dataclass(frozen=True)
class Settings:
    """The validated groups of a config (see :func:`parse_settings`)."""

    data: StreamDataConfig
    model: ModelConfig
    train: TrainConfig
    trainer: TrainerConfig
    logger: LoggerConfig


def parse_settings(cfg: DictConfig | Mapping[str, Any] | Settings) -> Settings:
    """Validate the ``data``, ``model``, ``train``, ``trainer`` and ``logger`` groups of ``cfg``
    (``train.precision`` as given: ``auto`` stays unresolved, see :func:`train_precision`); Settings
    already parsed are returned as they are."""
    if isinstance(cfg, Settings):
        return cfg
    if isinstance(cfg, Mapping):
        cfg = OmegaConf.create(dict(cfg))
    if cfg.get("data") is None:
        raise ConfigError("config has no 'data' group (a dataset root is required)")
    return Settings(
        data=as_stream_config(cfg.data),
        model=group_config(cfg, "model", ModelConfig),
        train=group_config(cfg, "train", TrainConfig),
        trainer=group_config(cfg, "trainer", TrainerConfig),
        logger=group_config(cfg, "logger", LoggerConfig),
    )
