"""Training stages, one LightningModule each (DESIGN.md §3): baseline → gaussian → evidential per stream,
then the gate on both streams' records. The driver that runs them as artifacts is
:mod:`uavfuse.workflow.training`; shared optimisation pieces live in :mod:`uavfuse.stages.common`, the
stages' settings in :mod:`uavfuse.stages.configs`. Importing this package loads neither: the
LightningModules are exported lazily, on first access, so the settings import without Lightning.
"""

from uavfuse.lazy import lazy_exports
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

__getattr__ = lazy_exports(__name__, _LAZY)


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
