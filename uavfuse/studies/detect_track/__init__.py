"""The detect-track study (``task: detect_track``): the study's appendix architecture — per stream a
SiamCAR-style tracker beside the detector, a state machine switching DETECT ↔ TRACK on four calibrated
thresholds — and a verification head, evaluated on the default data and on data with long absences.
Rooms: :mod:`~uavfuse.studies.detect_track.trackers` (the tracker stages as artifacts),
:mod:`~uavfuse.studies.detect_track.evaluate` (one split, frame by frame),
:mod:`~uavfuse.studies.detect_track.report` (table, figures, findings),
:mod:`~uavfuse.studies.detect_track.study` (the study). It imports the workflow, ``switching`` and the rooms
below them, never another study."""

from uavfuse.studies.detect_track.study import DetectTrackStudy

__all__ = ["DetectTrackStudy"]
