"""Detect-track on scripted detections and trackers: which branch decides, what is reported, which trackers
start, and that the fusion is the evaluation's."""

import math

import numpy as np
import pytest
import torch

from uavfuse.fusion.methods import Method, StreamOutputs, decide
from uavfuse.switching.loop import DetectTrack, tracked_outputs
from uavfuse.switching.switcher import DETECT, TRACK, Thresholds
from uavfuse.tracker.runtime import TrackedBox

THRESHOLDS = Thresholds(cls_det=0.3, loc_det=0.5, cls_trk=0.5, loc_trk=0.8)
FRAME = np.zeros((8, 8, 3), dtype=np.uint8)


def detection(box=None, b_uav=0.0, u=1.0, sigma2=math.inf):
    found = box is not None
    return StreamOutputs(
        torch.tensor([found]),
        torch.tensor([box if found else [math.nan] * 4], dtype=torch.float64),
        torch.tensor([0.9 if found else math.nan], dtype=torch.float64),
        torch.tensor([[b_uav, 1.0 - b_uav - u]], dtype=torch.float64),
        torch.tensor([u], dtype=torch.float64),
        torch.tensor([sigma2], dtype=torch.float64),
    )


NONE = detection()


class ScriptedTracker:
    def __init__(self, outputs):
        self.outputs, self.starts, self.steps = list(outputs), [], 0

    def start(self, frame, box):
        self.starts.append(np.asarray(box).tolist())

    def step(self, frame):
        self.steps += 1
        return self.outputs.pop(0)


def test_detect_track_switches_reports_and_starts_the_right_trackers():
    confident = TrackedBox(np.array([2.0, 2.0, 3.0, 3.0]), 0.9, (0.9, 0.0), 0.1, 0.2)
    tighter = TrackedBox(np.array([1.0, 1.0, 2.0, 2.0]), 0.9, (0.9, 0.0), 0.1, 0.1)
    lost = TrackedBox(np.array([5.0, 5.0, 3.0, 3.0]), 0.2, (0.1, 0.1), 0.8, 0.9)
    trackers = {
        "visible": ScriptedTracker([confident, lost]),
        "infrared": ScriptedTracker([tighter, lost, confident]),
    }
    run = DetectTrack(Method("dbf"), THRESHOLDS, trackers)
    both = {
        "visible": detection([1.0, 1.0, 4.0, 4.0], 0.9, 0.1, 0.2),
        "infrared": detection([3.0, 3.0, 2.0, 2.0], 0.9, 0.1, 0.3),
    }
    first = run.step(both, {"visible": FRAME, "infrared": FRAME})
    assert (first.state, first.reported, first.source) == (DETECT, True, "visible")  # lower σ̂² (DMS)
    assert first.box.tolist() == [1.0, 1.0, 4.0, 4.0]
    assert trackers["visible"].starts == [[1.0, 1.0, 4.0, 4.0]] and trackers["infrared"].starts == [
        [3.0, 3.0, 2.0, 2.0]
    ]
    frames = {"visible": FRAME, "infrared": FRAME}
    second = run.step({"visible": NONE, "infrared": NONE}, frames)  # tracking carries over a missed detection
    assert (second.state, second.reported, second.source) == (TRACK, True, "infrared")
    assert second.box.tolist() == [1.0, 1.0, 2.0, 2.0]
    third = run.step({"visible": NONE, "infrared": NONE}, frames)  # both trackers lost, nothing detected
    assert (third.state, third.reported, third.source) == (DETECT, False, None)
    ir_only = {"visible": NONE, "infrared": detection([4.0, 4.0, 2.0, 2.0], 0.95, 0.05, 0.2)}
    fourth = run.step(ir_only, frames)  # DBF of a vacuous and a confident opinion passes: restart IR only
    assert (fourth.state, fourth.reported, fourth.source) == (DETECT, True, "infrared")
    assert len(trackers["infrared"].starts) == 2 and len(trackers["visible"].starts) == 1
    fifth = run.step({"visible": NONE, "infrared": NONE}, frames)
    assert trackers["visible"].steps == 2 and trackers["infrared"].steps == 3  # the visible tracker was idle
    assert (fifth.state, fifth.source) == (TRACK, "infrared")


def test_the_fused_opinions_are_the_evaluations():
    dets = {
        "visible": detection([1.0, 1.0, 4.0, 4.0], 0.6, 0.3, 0.2),
        "infrared": detection([3.0, 3.0, 2.0, 2.0], 0.2, 0.7, 0.3),
    }
    outcome = DetectTrack(Method("dbf", 0.5), THRESHOLDS, {m: ScriptedTracker([]) for m in dets}).step(
        dets, {m: FRAME for m in dets}
    )
    expected = decide(Method("dbf", 0.5), dets)
    assert outcome.b_uav == float(expected.belief[0, 0]) and outcome.u == float(expected.uncertainty[0])
    assert tracked_outputs(None).sigma2.item() == math.inf and not tracked_outputs(None).detected.item()
    single = DetectTrack(Method("ir"), THRESHOLDS, {"infrared": ScriptedTracker([])})
    assert single.step({"infrared": NONE}, {"infrared": FRAME}).reported is False
    with pytest.raises(Exception, match="needs the streams"):
        DetectTrack(Method("dbf"), THRESHOLDS, {"infrared": ScriptedTracker([])}).step(
            {"infrared": NONE}, {"infrared": FRAME}
        )


def test_naive_switches_on_its_own_gate_signal_and_reports_it():
    # naive: b = mean of the beliefs, u = mean of the u's; its gate signal is 1 − b(uav), not u
    dets = {
        "visible": detection([1.0, 1.0, 4.0, 4.0], 0.8, 0.15, 0.2),
        "infrared": detection([3.0, 3.0, 2.0, 2.0], 0.6, 0.05, 0.3),
    }
    frames = {m: FRAME for m in dets}
    naive = Method("naive")
    u_passes = Thresholds(
        cls_det=0.2, loc_det=0.5, cls_trk=0.5, loc_trk=0.8
    )  # u 0.10 < 0.2, 1 − b = 0.3 is not
    outcome = DetectTrack(naive, u_passes, {m: ScriptedTracker([]) for m in dets}).step(dets, frames)
    assert outcome.u == pytest.approx(0.1) and outcome.signal == pytest.approx(1 - 0.7)
    assert outcome.reported is False  # decided on 1 − b(uav) = 0.3 ≥ 0.2, although u = 0.1 would pass
    passes = Thresholds(cls_det=0.35, loc_det=0.5, cls_trk=0.5, loc_trk=0.8)
    assert DetectTrack(naive, passes, {m: ScriptedTracker([]) for m in dets}).step(dets, frames).reported
    dbf = DetectTrack(Method("dbf"), u_passes, {m: ScriptedTracker([]) for m in dets}).step(dets, frames)
    assert dbf.signal == dbf.u  # an uncertainty-gated method's signal is its u
