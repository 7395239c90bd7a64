"""Detect-track on one split: every (method, tracking configuration) over every sequence, frame by frame.

Detections are the streams' records (every frame: detect-track needs ``data.frame_stride = 1``); the
frames are decoded once per sequence, in order, and shared by every run; each run is one
:class:`~uavfuse.switching.loop.DetectTrack` per sequence with its own
:class:`~uavfuse.tracker.runtime.StreamTracker` per stream (the networks are shared, the states are not).

A run's frames become a :class:`~uavfuse.fusion.methods.MethodOutput` (the deciding branch's fused opinion,
DMS source, box and σ̂²; gate signal 0 where a box was reported and 1 elsewhere, so ``emitted(0.5)`` is the
reported set) and are scored by the evaluation (:func:`~uavfuse.evaluation.scoring.split_metrics`: ``acc``,
``miou``), plus ``track_share`` (frames decided in TRACK) and ``switches_per_100`` (DETECT↔TRACK changes
per 100 frames).

Calibration (:func:`calibrated_thresholds`, one pass on val with permissive thresholds: detection at the
method's θ_cls with any σ̂², tracking at any u and σ̂²): the 95th percentiles of the gate signal (u_fused;
1 − b_fused(uav) for ``naive``, the signal the switch compares with θ_cls) and of σ̂²_best over
successful initiations (DETECT frames that started tracking on the target, IoU ≥ 1e-5) and over frames
where tracking was maintained on the target (TRACK frames, IoU ≥ 1e-5); a group without frames keeps the
permissive value.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.errors import ConfigError
from uavfuse.evaluation.scoring import Scored, acc_per_sequence, score_candidates, split_metrics
from uavfuse.fusion.methods import Method, MethodOutput, StreamOutputs, apply_method, method_modalities
from uavfuse.records.paired import PairedFrames
from uavfuse.switching.loop import DetectTrack, frame_outputs, outcomes_output
from uavfuse.switching.switcher import PERCENTILE, Thresholds
from uavfuse.tracker.model import SiamTracker
from uavfuse.tracker.runtime import StreamTracker

SUCCESS_IOU = 1e-5
REPORTED = 0.5  # the θ at which a run's output emits exactly its reported boxes (gate signal 0 or 1)
VERIFICATION = {"detect_track_peak": "peak", "detect_track_verify": "verify"}


@dataclass(frozen=True)
class Run:
    """One method under one tracking configuration and its thresholds."""

    method: Method
    configuration: str
    thresholds: Thresholds


@dataclass(frozen=True)
class RunFrames:
    """A run's per-frame results over a split's paired frames: ``state`` (True: TRACK), the method's
    ``output``, its ground truth under the evaluation's protocol (``scored``: each frame's IoU with its
    source stream's ground truth, 0 without a box) and ``signal``, the deciding branch's gate signal (what
    the switch compared with θ_cls: u_fused, or 1 − b_fused(uav) for ``naive``)."""

    track: np.ndarray
    output: MethodOutput
    scored: Scored
    signal: np.ndarray


def run_split(
    dataset: AntiUAVDataset,
    paired: PairedFrames,
    runs: Sequence[Run],
    nets: Mapping[str, Mapping[str, SiamTracker]],
    *,
    device: torch.device | None = None,
) -> dict[Run, RunFrames]:
    """Every run over every sequence of ``paired`` (records of ``dataset``'s split); ``nets[configuration]
    [modality]`` is the tracker network of a stream under a configuration, run on ``device`` (the CPU
    when None)."""
    device = torch.device("cpu") if device is None else device
    modalities = tuple(paired.streams)
    outputs = {m: StreamOutputs.of(paired.stream(m)) for m in modalities}
    rows: dict[Run, list] = {run: [] for run in runs}
    for k, name in enumerate(paired.sequences):
        index = np.flatnonzero(paired.sequence_id == k)
        if not np.array_equal(paired.frame[index], np.arange(index.size)):
            raise ConfigError(f"{name}: detect-track needs a record for every frame (data.frame_stride=1)")
        seq = dataset[name]
        loops = {}
        for run in runs:
            streams = method_modalities(run.method.name, modalities)
            trackers = {
                m: StreamTracker(nets[run.configuration][m], device, VERIFICATION[run.configuration])
                for m in streams
            }
            loops[run] = DetectTrack(run.method, run.thresholds, trackers)
        decoders = [seq.frames(m, 0, index.size) for m in modalities]
        for i, images in zip(index, zip(*decoders, strict=True), strict=True):
            frames = dict(zip(modalities, images, strict=True))
            detections = {m: frame_outputs(outputs[m], int(i)) for m in modalities}
            for run, loop in loops.items():
                rows[run].append(loop.step(detections, frames))
    return {run: _run_frames(run, rows[run], paired) for run in runs}


def _run_frames(run: Run, outcomes: list, paired: PairedFrames) -> RunFrames:
    name = run.method.name
    output, track = outcomes_output(name, method_modalities(name, tuple(paired.streams)), outcomes)
    signal = np.array([o.signal for o in outcomes], dtype=np.float64)
    return RunFrames(track, output, score_candidates(output, paired), signal)


def run_metrics(frames: RunFrames, paired: PairedFrames, variant: str) -> dict[str, float]:
    """``acc``, ``miou``, ``track_share`` and ``switches_per_100`` of a run (module docs)."""
    metrics = split_metrics(frames.output, frames.scored, paired, REPORTED, variant)
    same_sequence = paired.sequence_id[1:] == paired.sequence_id[:-1]
    switches = int((frames.track[1:] != frames.track[:-1])[same_sequence].sum())
    return {
        "acc": metrics["acc"],
        "miou": metrics["miou"],
        "track_share": float(frames.track.mean()),
        "switches_per_100": 100.0 * switches / max(len(frames.track), 1),
    }


def run_acc_per_sequence(frames: RunFrames, paired: PairedFrames, variant: str) -> np.ndarray:
    """A run's Acc per sequence of ``paired`` (float64 [sequences]; ``acc`` of :func:`run_metrics` is
    their mean)."""
    return acc_per_sequence(frames.output, frames.scored, paired, REPORTED, variant)


def detect_gated(paired: PairedFrames, method: Method, thresholds: Thresholds) -> MethodOutput:
    """Detection only under detect-track's DETECT-branch gates (tracking off): a frame reports its DMS
    box iff the box exists, b(uav) > b(bg), the gate signal < θ_cls_det and σ̂²_best < θ_loc_det; as a
    :class:`MethodOutput` whose ``emitted(REPORTED)`` is that set."""
    out = apply_method(method, paired)
    passes = out.emitted(thresholds.cls_det) & (out.sigma2 < thresholds.loc_det)
    return dataclasses.replace(out, gate_signal=np.where(passes, 0.0, 1.0))


def permissive(theta_cls: float) -> Thresholds:
    """The calibration pass's thresholds: detection at ``theta_cls`` with any σ̂², tracking at any u, σ̂²."""
    return Thresholds(cls_det=theta_cls, loc_det=math.inf, cls_trk=1.0 + 1e-9, loc_trk=math.inf)


def calibration_frames(frames: RunFrames) -> tuple[np.ndarray, np.ndarray]:
    """bool [N] each: the frames that started tracking on the target and those that kept it (module docs)."""
    success = frames.scored.iou >= SUCCESS_IOU
    return ~frames.track & frames.output.emitted(REPORTED) & success, frames.track & success


def calibrated_thresholds(frames: RunFrames, start: Thresholds) -> Thresholds:
    """The thresholds from a calibration pass run at ``start`` (module docs)."""
    out = frames.output
    started, maintained = calibration_frames(frames)

    def p95(values: np.ndarray, mask: np.ndarray, fallback: float) -> float:
        chosen = values[mask & np.isfinite(values)]
        return float(np.percentile(chosen, PERCENTILE)) if chosen.size else fallback

    return Thresholds(
        cls_det=p95(frames.signal, started, start.cls_det),
        loc_det=p95(out.sigma2, started, start.loc_det),
        cls_trk=p95(frames.signal, maintained, start.cls_trk),
        loc_trk=p95(out.sigma2, maintained, start.loc_trk),
    )
