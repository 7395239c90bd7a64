"""Training stages, one LightningModule each (DESIGN.md §3): baseline → gaussian → evidential per stream,
then the gate on both streams' records. The driver that runs them as artifacts is
:mod:`uavfuse.study.training`; shared optimisation pieces live in :mod:`uavfuse.stages.common`, the
stages' settings in :mod:`uavfuse.stages.configs`. Importing this package loads neither: the
LightningModules are exported lazily, on first access, so the settings import without Lightning.
"""

import importlib
from typing import Any

from uavfuse.stages.configs import (
    DetectorStageConfig,
    EvidentialConfig,
    GateConfig,
    GaussianConfig,
    TrackerStageConfig,
)

_LAZY = {
    "BaselineStage": "uavfuse.stages.baseline",
    "EvidentialStage": "uavfuse.stages.evidential",
    "GateStage": "uavfuse.stages.gate",
    "GaussianStage": "uavfuse.stages.gaussian",
    "TrackerStage": "uavfuse.stages.tracker",
}


def __getattr__(name: str) -> Any:
    """Import a lazily exported name (:data:`_LAZY`) on first access (PEP 562)."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


__all__ = [
    "BaselineStage",
    "DetectorStageConfig",
    "EvidentialConfig",
    "EvidentialStage",
    "GateConfig",
    "GateStage",
    "GaussianConfig",
    "GaussianStage",
    "TrackerStage",
    "TrackerStageConfig",
]
