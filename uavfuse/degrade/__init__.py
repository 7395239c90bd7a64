"""Controlled modality degradation: per-frame image corruptions with severities 0–4 (0 = the identity).

:mod:`uavfuse.degrade.corruptions` holds the physical models and :func:`corrupt`, the one entry point.
"""

from uavfuse.degrade.corruptions import CORRUPTIONS, SEVERITIES, Corruption, corrupt

__all__ = ["CORRUPTIONS", "SEVERITIES", "Corruption", "corrupt"]
