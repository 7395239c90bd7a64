"""uavfuse: uncertainty-aware RGB-thermal anti-UAV detection with evidential fusion.

Subpackages point one way: ``evidential`` and ``metrics`` import nothing of ours; ``data`` imports
nothing above it; ``detector`` imports ``evidential`` and ``data``'s letterbox geometry; ``stages``
import ``detector`` and ``data``; ``records`` → ``fusion`` → ``evaluation`` → ``study`` each import what
is below them; ``bench`` times ``detector`` and ``fusion``; ``report`` reads MLflow and artifacts;
only ``cli`` imports ``study``, and nothing imports ``cli``.
"""

__version__ = "0.1.0"
