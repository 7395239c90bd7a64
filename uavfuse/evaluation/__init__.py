"""Evaluation: score a method's decisions on per-frame records under the study's protocol.

``evaluate_records`` is the public face (a stable API): one split's records of each stream, one
method, a fixed θ_cls → every scalar metric. An evaluation job (:func:`evaluate_method`) calibrates
θ_cls on val and runs the same scoring on every split. The protocol (which ground truth each method
is scored against, AP, Acc, ECE, gate conventions) is stated in :mod:`uavfuse.evaluation.scoring`.

Importing this package loads nothing: its names come from :mod:`~uavfuse.evaluation.job` (which needs
pandas) on first access, so the streaming detector scores frames (:mod:`~uavfuse.evaluation.scoring`)
without loading pandas. Imports ``fusion``, ``records``, ``metrics``, ``evidential`` and ``names``;
nothing of the workflow or the studies.
"""

from uavfuse.lazy import lazy_exports

_LAZY = {
    "THETA_GRID": "uavfuse.evaluation.scoring",
    "Evaluation": "uavfuse.evaluation.job",
    "evaluate_method": "uavfuse.evaluation.job",
    "evaluate_records": "uavfuse.evaluation.job",
}

__getattr__ = lazy_exports(__name__, _LAZY)


__all__ = ["THETA_GRID", "Evaluation", "evaluate_method", "evaluate_records"]
