"""The robustness study: the trained detectors under controlled modality degradation (``uavfuse.degrade``),
every fusion method per condition, and where conflict-aware fusion differs from ABF.

:func:`run_robustness` (``make run EXP=robustness``) is the entry point; see
:mod:`uavfuse.robustness.study` for its steps.
"""

from uavfuse.robustness.study import RobustnessResult, run_robustness

__all__ = ["RobustnessResult", "run_robustness"]
