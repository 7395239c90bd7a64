"""uavfuse: uncertainty-aware RGB-thermal anti-UAV detection with evidential fusion.

Subpackages point one way: ``evidential`` and ``metrics`` import nothing of ours; ``data`` imports
nothing above it; ``detector`` imports ``evidential`` and ``data``'s letterbox geometry; ``stages``
import ``detector`` and ``data``; ``records`` → ``fusion`` → ``evaluation`` → ``study`` each import what
is below them; ``switching`` (detect-track's state machine) imports ``fusion`` and ``tracker``, and only
``streaming`` and ``detect_track`` import it; ``bench`` times ``streaming``'s frame → decision loop;
``report`` reads MLflow and artifacts; ``streaming`` and the derived studies open a trained study through
``study.trained`` and ``study.networks``, only ``cli`` imports the study's driver, and nothing imports
``cli``.
"""

__version__ = "0.1.0"
