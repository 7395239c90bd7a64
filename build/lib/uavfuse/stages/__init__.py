"""Training stages, one LightningModule each (DESIGN.md §3): baseline → gaussian → evidential per stream,
then the gate on both streams' records. The driver that runs them as artifacts is
:mod:`uavfuse.study.training`; shared optimisation pieces live in :mod:`uavfuse.stages.common`.
"""

from uavfuse.stages.baseline import BaselineStage, DetectorStageConfig, LossConfig
from uavfuse.stages.common import ModelEMA, OptimConfig, StepSchedule, build_optimizer, param_groups
from uavfuse.stages.evidential import EvidentialConfig, EvidentialStage
from uavfuse.stages.gate import GateConfig, GateStage
from uavfuse.stages.gaussian import GaussianConfig, GaussianStage

__all__ = [
    "BaselineStage",
    "DetectorStageConfig",
    "EvidentialConfig",
    "EvidentialStage",
    "GateConfig",
    "GateStage",
    "GaussianConfig",
    "GaussianStage",
    "LossConfig",
    "ModelEMA",
    "OptimConfig",
    "StepSchedule",
    "build_optimizer",
    "param_groups",
]
