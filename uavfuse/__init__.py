"""uavfuse: uncertainty-aware RGB-thermal anti-UAV detection with evidential fusion.

Subpackages point one way: ``evidential`` and ``metrics`` import nothing of ours; ``detector``
imports ``evidential``; ``stages`` import ``detector`` and ``data``; ``evaluation`` scores records with
the fusion methods of ``pipeline.methods``; the rest of ``pipeline`` imports everything below it;
``report`` reads MLflow and artifacts; only ``cli`` imports ``pipeline``.
"""

__version__ = "0.1.0"
