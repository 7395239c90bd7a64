"""Controlled modality degradation at severities 0–4 (0 = the identity).

:mod:`uavfuse.degrade.corruptions` holds the per-frame physical models and :func:`corrupt`;
:mod:`uavfuse.degrade.temporal` the frame maps of dropouts and stream offsets (:func:`frame_maps`).
"""

from uavfuse.degrade.corruptions import CORRUPTIONS, SEVERITIES, Corruption, corrupt
from uavfuse.degrade.temporal import BLACK, TEMPORAL, frame_maps

__all__ = ["BLACK", "CORRUPTIONS", "SEVERITIES", "TEMPORAL", "Corruption", "corrupt", "frame_maps"]
