"""Controlled modality degradation at severities 0–4 (0 = the identity).

:mod:`uavfuse.degrade.corruptions` holds the per-frame physical models and :func:`corrupt`;
:mod:`uavfuse.degrade.temporal` the frame maps of dropouts and stream offsets (:func:`frame_maps`);
:mod:`uavfuse.degrade.apply` streams one modality's frames under either kind (:func:`degrade_frames`).
"""

from uavfuse.degrade.apply import KNOWN, SCOPES, Degradation, degrade_frames, known_names
from uavfuse.degrade.corruptions import CORRUPTIONS, SEVERITIES, Corruption, corrupt
from uavfuse.degrade.temporal import LOST, TEMPORAL, frame_maps

__all__ = [
    "KNOWN",
    "SCOPES",
    "LOST",
    "CORRUPTIONS",
    "Degradation",
    "SEVERITIES",
    "TEMPORAL",
    "Corruption",
    "corrupt",
    "degrade_frames",
    "frame_maps",
    "known_names",
]
