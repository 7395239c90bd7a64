"""Detect-track on one sequence, frame by frame: the detectors' and the trackers' opinions, fused, switched.

One :class:`DetectTrack` per sequence and method. Each frame brings every stream's detection (its record
columns' outputs, :class:`~uavfuse.fusion.methods.StreamOutputs` of one frame) and its image; the method
fuses the detections with the evaluation's code (:func:`~uavfuse.fusion.methods.decide`: operator, DMS, the
gate signal), and, in TRACK, the trackers' outputs the same way (a tracker always reports a box; its
``objectness`` is the peak's score, for the objectness encoding). The state machine
(:class:`~uavfuse.switching.switcher.Switcher`) decides from the two fused signals (the gate signal —
u_fused, or 1 − b_fused(uav) for ``naive`` and ``gated`` — against θ_cls, σ̂² of the DMS box as σ̂²_best):

- a frame decided by a passing tracking reports the trackers' DMS box;
- otherwise the detection decides it; when it passes, it reports the detection's DMS box and starts (or
  restarts) the tracker of every stream that detected, from that stream's own box in this frame (a
  stream that did not detect has no tracker until the next start, and counts as not detecting in TRACK).

Trackers are anything with ``start(frame, box_xywh)`` and ``step(frame) -> TrackedBox``
(:class:`uavfuse.tracker.runtime.StreamTracker`), one per stream the method reads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple, Protocol

import numpy as np
import torch

from uavfuse.fusion.methods import (
    Decisions,
    GateFn,
    Method,
    MethodOutput,
    StreamOutputs,
    decide,
    method_modalities,
    says_uav,
)
from uavfuse.switching.switcher import DETECT, TRACK, Signal, Switcher, Thresholds
from uavfuse.tracker.runtime import TrackedBox


class Tracker(Protocol):
    def start(self, frame: np.ndarray, box_xywh: np.ndarray) -> None: ...

    def step(self, frame: np.ndarray) -> TrackedBox: ...


class FrameOutcome(NamedTuple):
    """One frame decided: ``state`` (DETECT or TRACK: the branch that decided it), ``reported``, the fused
    ``b_uav``, ``b_bg``, ``u`` and ``sigma2`` of that branch, its DMS ``source`` (a modality, or None),
    ``box`` (``[x, y, w, h]`` in the source's pixels; NaN when none), AP's ranking ``score`` and the
    branch's gate ``signal`` (what θ_cls is compared with: u_fused, or 1 − b_fused(uav) for ``naive`` and
    ``gated``)."""

    state: str
    reported: bool
    b_uav: float
    b_bg: float
    u: float
    sigma2: float
    source: str | None
    box: np.ndarray
    score: float
    signal: float


def tracked_outputs(tracked: TrackedBox | None) -> StreamOutputs:
    """A tracker's output on one frame as fusion inputs (no tracker: the no-detection outputs)."""
    if tracked is None:
        nan = torch.full((1,), math.nan, dtype=torch.float64)
        return StreamOutputs(
            torch.zeros(1, dtype=torch.bool),
            torch.full((1, 4), math.nan, dtype=torch.float64),
            nan,
            torch.zeros(1, 2, dtype=torch.float64),
            torch.ones(1, dtype=torch.float64),
            torch.full((1,), math.inf, dtype=torch.float64),
        )
    return StreamOutputs(
        torch.ones(1, dtype=torch.bool),
        torch.as_tensor(np.asarray(tracked.box, dtype=np.float64)[None]),
        torch.tensor([tracked.score], dtype=torch.float64),
        torch.tensor([tracked.belief], dtype=torch.float64),
        torch.tensor([tracked.u], dtype=torch.float64),
        torch.tensor([tracked.sigma2], dtype=torch.float64),
    )


def _signal(decisions: Decisions) -> Signal:
    says = bool(says_uav(decisions.belief[0])) and int(decisions.source[0]) >= 0
    return Signal(says, float(decisions.gate_signal[0]), float(decisions.sigma2[0]))


def _outcome(state: str, reported: bool, decisions: Decisions) -> FrameOutcome:
    source = int(decisions.source[0])
    return FrameOutcome(
        state,
        reported,
        float(decisions.belief[0, 0]),
        float(decisions.belief[0, 1]),
        float(decisions.uncertainty[0]),
        float(decisions.sigma2[0]),
        decisions.modalities[source] if source >= 0 else None,
        decisions.box[0].numpy().astype(np.float64),
        float(decisions.score[0]),
        float(decisions.gate_signal[0]),
    )


class DetectTrack:
    """Detect-track of ``method`` on one sequence (module docs); ``trackers`` maps each stream the method
    reads to its tracker."""

    def __init__(
        self,
        method: Method,
        thresholds: Thresholds,
        trackers: Mapping[str, Tracker],
        *,
        gate: GateFn | None = None,
    ) -> None:
        self.method, self.gate = method, gate
        self.modalities = method_modalities(method.name, tuple(trackers))
        self.trackers = trackers
        self.switch = Switcher(thresholds)
        self.started: set[str] = set()

    def _decide(self, streams: Mapping[str, StreamOutputs]) -> Decisions:
        return decide(self.method, streams, gate=self.gate)

    def step(self, detections: Mapping[str, StreamOutputs], frames: Mapping[str, np.ndarray]) -> FrameOutcome:
        """Decide one frame from each stream's detection (one frame) and image."""
        tracked = None
        if self.switch.state == TRACK:
            outputs = {
                m: tracked_outputs(self.trackers[m].step(frames[m]) if m in self.started else None)
                for m in self.modalities
            }
            tracked = self._decide(outputs)
        decided: list[Decisions] = []  # the detection decision, made only when it decides the frame

        def detection() -> Signal:
            decided.append(self._decide(detections))
            return _signal(decided[0])

        step = self.switch.step(detection, None if tracked is None else _signal(tracked))
        if step.state == TRACK:
            return _outcome(TRACK, True, tracked)
        detected = decided[0]
        if step.next_state == TRACK:  # a passing detection (re)starts the detecting streams' trackers
            self.started = {m for m in self.modalities if bool(detections[m].detected[0])}
            for m in self.started:
                self.trackers[m].start(frames[m], detections[m].box[0].numpy())
        return _outcome(DETECT, step.reported, detected)


def frame_outputs(outputs: StreamOutputs, i: int) -> StreamOutputs:
    """Frame ``i`` of a stream's per-frame outputs (tensors over N frames) as outputs of one frame."""
    return StreamOutputs(*(t[i : i + 1] for t in outputs))


def outcomes_output(
    method: str, modalities: tuple[str, ...], outcomes: list[FrameOutcome]
) -> tuple[MethodOutput, np.ndarray]:
    """Frames decided by detect-track as a :class:`~uavfuse.fusion.methods.MethodOutput` (the deciding
    branch's fused opinion, DMS source, box, σ̂² and ranking score; gate signal 0 where a box was reported
    and 1 elsewhere, so ``emitted(0.5)`` is the reported set, scored by the evaluation's code) and bool [N],
    TRACK-decided."""
    reported = np.array([o.reported for o in outcomes])
    belief = np.array([[o.b_uav, o.b_bg] for o in outcomes])
    u = np.array([o.u for o in outcomes])
    source = np.array(
        [-1 if o.source is None else modalities.index(o.source) for o in outcomes], dtype=np.int64
    )
    output = MethodOutput(
        method=method,
        modalities=modalities,
        belief=belief,
        uncertainty=u,
        gate_signal=np.where(reported, 0.0, 1.0),
        score=np.array([o.score for o in outcomes]),
        source=source,
        box=np.stack([o.box for o in outcomes]),
        sigma2=np.array([o.sigma2 for o in outcomes]),
    )
    return output, np.array([o.state == TRACK for o in outcomes])
