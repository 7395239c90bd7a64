"""uavfuse: uncertainty-aware RGB-thermal anti-UAV detection with evidential fusion.

Subpackages point one way: ``names`` (the modalities, splits and methods) imports nothing;
``evidential`` and ``metrics`` import nothing of ours but ``names``; ``data`` imports
nothing above it; ``detector`` imports ``evidential`` and ``data``'s letterbox geometry; ``stages``
import ``detector`` and ``data``; ``records`` → ``fusion`` → ``evaluation`` → ``workflow`` (the
machinery: artifacts, training, inference, evaluation jobs, MLflow runs, workers, sweeps, the trained
study's handle) → ``studies`` each import what is below them; ``switching`` (detect-track's state
machine) imports ``fusion`` and ``tracker``, and only ``streaming`` and ``studies.detect_track`` import
it; ``bench`` times ``streaming``'s frame → decision loop; ``report`` reads MLflow and artifacts;
``streaming`` opens a trained study through ``workflow.trained`` and ``workflow.networks``; a study
imports no other study, only ``cli`` imports ``studies``, and nothing imports ``cli``.
"""

__version__ = "0.1.0"
