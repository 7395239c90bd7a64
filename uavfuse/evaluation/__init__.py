"""Evaluation: score a method's decisions on per-frame records under the study's protocol.

``evaluate_records`` is the public face (a stable API): one split's records of each stream, one
method, a fixed θ_cls → every scalar metric. An evaluation job (:func:`evaluate_method`) calibrates
θ_cls on val and runs the same scoring on every split. The protocol (which ground truth each method
is scored against, AP, Acc, ECE, gate conventions) is stated in :mod:`uavfuse.evaluation.scoring`.

Importing this package loads nothing: its names come from :mod:`~uavfuse.evaluation.job` (which needs
pandas) on first access, so the streaming detector scores frames (:mod:`~uavfuse.evaluation.scoring`)
without loading pandas.
"""

import importlib
from typing import Any

_LAZY = {
    "SPLITS": "uavfuse.evaluation.job",
    "THETA_GRID": "uavfuse.evaluation.scoring",
    "Evaluation": "uavfuse.evaluation.job",
    "evaluate_method": "uavfuse.evaluation.job",
    "evaluate_records": "uavfuse.evaluation.job",
}


def __getattr__(name: str) -> Any:
    """Import a lazily exported name (:data:`_LAZY`) on first access (PEP 562)."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


__all__ = ["SPLITS", "THETA_GRID", "Evaluation", "evaluate_method", "evaluate_records"]
