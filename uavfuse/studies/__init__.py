"""The studies: each a :class:`~uavfuse.studies.base.Study` of one trained study's config, run by
``uavfuse run`` under its ``task``.

- ``study``: :class:`~uavfuse.studies.main.study.MainStudy`, the main job (train, record, fuse, evaluate,
  bench, report);
- ``robustness``: :class:`~uavfuse.studies.robustness.RobustnessStudy`, the trained detectors under
  controlled degradation;
- ``detect_track``: :class:`~uavfuse.studies.detect_track.DetectTrackStudy`, detect-track switching with
  trackers beside the detectors.

A study imports the workflow (artifacts, training, inference, MLflow runs, workers) and everything below
it, never another study; nothing but ``uavfuse.cli`` imports a study. The table below is read without
importing any study.
"""

from __future__ import annotations

import importlib

from omegaconf import DictConfig

from uavfuse.errors import ConfigError

TASKS = {
    "study": "uavfuse.studies.main.study:MainStudy",
    "robustness": "uavfuse.studies.robustness:RobustnessStudy",
    "detect_track": "uavfuse.studies.detect_track:DetectTrackStudy",
}


def study_of(cfg: DictConfig):
    """The study that ``cfg.task`` names, on ``cfg`` (ConfigError naming ``task`` for an unknown one)."""
    if cfg.task not in TASKS:
        raise ConfigError(f"task must be one of {tuple(TASKS)}, got {cfg.task!r}")
    module, name = TASKS[cfg.task].split(":")
    return getattr(importlib.import_module(module), name)(cfg)
