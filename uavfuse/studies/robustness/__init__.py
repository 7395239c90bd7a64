"""The robustness study: the trained detectors under controlled modality degradation (``uavfuse.degrade``),
every fusion method per condition, and where conflict-aware fusion differs from ABF.

:class:`RobustnessStudy` (``make run EXP=robustness``) is the study; see
:mod:`uavfuse.studies.robustness.study` for its steps. Rooms: ``conditions`` (the corruption grid),
``records`` (the trained and the corrupted streams' records), ``evaluate`` (metrics per setting and
condition), ``tables``, ``figures`` and ``findings`` (the report). It imports the workflow and the
rooms below it, never another study. The study is exported lazily, so that a worker building records
imports only what ``records`` needs (no Lightning, no report).
"""

from uavfuse.lazy import lazy_exports

__all__ = ["RobustnessStudy"]
__getattr__ = lazy_exports(__name__, {"RobustnessStudy": "uavfuse.studies.robustness.study"})
