"""The detect-track study (``task: detect_track``): the study's appendix architecture — per stream a
SiamCAR-style tracker beside the detector, a state machine switching DETECT ↔ TRACK on four calibrated
thresholds — and a verification head, evaluated on the default data and on data with long absences.
Rooms: :mod:`~uavfuse.detect_track.trackers` (the tracker stages as artifacts),
:mod:`~uavfuse.detect_track.evaluate` (one split, frame by frame), :mod:`~uavfuse.detect_track.report`
(table, figures, findings), :mod:`~uavfuse.detect_track.study` (the study)."""

from uavfuse.detect_track.study import DetectTrackResult, run_detect_track

__all__ = ["DetectTrackResult", "run_detect_track"]
