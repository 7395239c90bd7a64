"""The streaming loop: paired batches → each stream's detection → the method's decisions, batch by batch.

Per batch (:class:`StreamingDetector`'s steps ``read`` → ``preprocess`` → ``forward`` → ``postprocess`` →
``fuse``), every stream's detector produces that stream's record columns
(:func:`uavfuse.records.inference.output_records`, the function record inference runs), the streams are
paired without a join (:func:`uavfuse.records.paired.pair_sequence_batch`) and the method decides
(:func:`uavfuse.fusion.methods.apply_method` and ``MethodOutput.emitted``, the evaluation's code): so on
the same frames ``detect`` decides exactly what the evaluation decides from the records. With labels,
Acc is accumulated as additive per-sequence counts (:func:`uavfuse.evaluation.scoring.acc_counts`), so
memory stays constant however long the video is. The efficiency bench (:mod:`uavfuse.bench`) times the
same steps.

With detect-track (``tracking``, a :class:`~uavfuse.switching.loop.DetectTrack` of the same method) the
frames are decided one by one by the study's state machine, detectors and trackers, the same loop the
detect-track study runs.

In ``decide``, decoding and letterboxing run ahead in a thread (:func:`uavfuse.streaming.threads.prefetch`).
The time spent in the networks' forward passes is measured by forward hooks (CUDA synchronised), for the
model-only frame rate.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from uavfuse.data.stream import normalise_images
from uavfuse.detector import DetectorOutput, fold_for_inference, inference_copy
from uavfuse.evaluation.scoring import acc_counts, score_candidates
from uavfuse.fusion.methods import (
    FUSION_ORDER,
    GateFn,
    Method,
    MethodOutput,
    StreamOutputs,
    apply_method,
    stream_conflict,
)
from uavfuse.metrics import AccCounts
from uavfuse.records.inference import output_records
from uavfuse.records.paired import PairedFrames, pair_sequence_batch
from uavfuse.streaming.inputs import PairedInput
from uavfuse.streaming.reader import PairedBatch, paired_batches
from uavfuse.streaming.threads import prefetch
from uavfuse.switching.loop import DetectTrack, frame_outputs, outcomes_output

REPORTED = 0.5  # the θ at which a detect-track output's emitted frames are its reported ones


@dataclass(frozen=True)
class Rule:
    """How a paired frame is decided: the method (its name, λ and opinion encoding), θ_cls (None only
    under detect-track, whose thresholds replace the output gate), the gate MLP (for ``gated``) and the
    Acc variant."""

    method: Method
    theta: float | None
    gate: GateFn | None = None
    acc_variant: str = "antiuav"


class BatchDecisions(NamedTuple):
    """One batch decided: the batch itself, its paired records, the method's output, ``emitted`` bool [B],
    ``conflict`` float64 [B] (C between the visible and infrared opinions; NaN with one stream), when the
    input is labelled the batch's Acc counts (they add up over batches, else None) and, with detect-track,
    ``track`` bool [B] (the frame was decided in TRACK; else None)."""

    batch: PairedBatch
    paired: PairedFrames
    out: MethodOutput
    emitted: np.ndarray
    conflict: np.ndarray
    acc: AccCounts | None
    track: np.ndarray | None = None


class ForwardClock:
    """Seconds spent in the forward passes of ``models`` (hooks; CUDA synchronised on each side)."""

    def __init__(self, models: Mapping[str, nn.Module], device: torch.device) -> None:
        self.seconds = 0.0
        self._cuda = device.type == "cuda"
        self._device = device
        self._started = 0.0
        for model in models.values():
            model.register_forward_pre_hook(self._start)
            model.register_forward_hook(self._stop)

    def _now(self) -> float:
        if self._cuda:
            torch.cuda.synchronize(self._device)
        return time.perf_counter()

    def _start(self, *_) -> None:
        self._started = self._now()

    def _stop(self, *_) -> None:
        self.seconds += self._now() - self._started


class Fused(NamedTuple):
    """One batch fused: its paired records, the method's output and ``emitted`` bool [B]."""

    paired: PairedFrames
    out: MethodOutput
    emitted: np.ndarray


class StreamingDetector:
    """Both streams' detectors (``{modality: YOLOv5}`` with both heads; batch norm folded, on a copy
    unless ``copy`` is False: then the caller hands the networks over) on ``device``, with each stream's
    network input ``input_hw`` (H, W) and confidence threshold.

    One batch is decided in five steps, each callable on its own (the bench times them one by one):
    :meth:`read` (decoding and letterboxing), :meth:`preprocess`, :meth:`forward`, :meth:`postprocess`
    and :meth:`fuse`; :meth:`decide_batch` is these steps composed. A batch holds the streams it was read
    with, so reading a subset of the streams runs only their networks."""

    def __init__(
        self,
        models: Mapping[str, nn.Module],
        input_hw: Mapping[str, tuple[int, int]],
        *,
        conf_thres: float,
        device: torch.device,
        copy: bool = True,
    ) -> None:
        order = [m for m in FUSION_ORDER if m in models] + [m for m in models if m not in FUSION_ORDER]
        prepare = inference_copy if copy else fold_for_inference
        self.models = {m: prepare(models[m]).to(device, memory_format=torch.channels_last) for m in order}
        self.input_hw = {m: tuple(input_hw[m]) for m in order}
        self.conf_thres = conf_thres
        self.device = device
        self.clock = ForwardClock(self.models, device)

    def read(
        self, source: PairedInput, batch_size: int, modalities: Sequence[str] | None = None
    ) -> Iterator[PairedBatch]:
        """Paired batches of ``source`` (:func:`~uavfuse.streaming.reader.paired_batches`, decoded in the
        caller's thread) for ``modalities`` (default: every stream of the detector)."""
        streams = tuple(self.models) if modalities is None else tuple(modalities)
        return paired_batches(source, {m: self.input_hw[m] for m in streams}, batch_size)

    def preprocess(self, batch: PairedBatch) -> dict[str, torch.Tensor]:
        """Each stream's images on the device, normalised, channels last: float32 [B, 3, H, W]."""
        return {
            m: normalise_images(images.to(self.device)).contiguous(memory_format=torch.channels_last)
            for m, images in batch.images.items()
        }

    def forward(self, images: Mapping[str, torch.Tensor]) -> dict[str, DetectorOutput]:
        """Each stream's network on its preprocessed images."""
        return {m: self.models[m](x) for m, x in images.items()}

    def postprocess(
        self, batch: PairedBatch, outputs: Mapping[str, DetectorOutput]
    ) -> dict[str, dict[str, np.ndarray]]:
        """Each stream's record columns (:func:`uavfuse.records.inference.output_records`) of ``batch``."""
        return {
            m: output_records(out, self.models[m], batch.meta[m], self.conf_thres)
            for m, out in outputs.items()
        }

    @staticmethod
    def fuse(name: str, records: Mapping[str, Mapping[str, np.ndarray]], rule: Rule) -> Fused:
        """The streams' ``records`` of one batch of sequence ``name`` paired and decided under ``rule``
        (θ_cls set)."""
        paired = pair_sequence_batch(name, records)
        gate = rule.gate if rule.method.name == "gated" else None
        out = apply_method(rule.method, paired, gate=gate)
        return Fused(paired, out, out.emitted(rule.theta))

    def decide_batch(
        self, batch: PairedBatch, source: PairedInput, rule: Rule, tracking: DetectTrack | None = None
    ) -> BatchDecisions:
        """One batch of ``source`` decided under ``rule``, or frame by frame by ``tracking`` (detect-track
        of the same method; its reported frames are the emitted ones)."""
        track = None
        with torch.inference_mode():
            records = self.postprocess(batch, self.forward(self.preprocess(batch)))
            if tracking is None:
                paired, out, emitted = self.fuse(source.name, records, rule)
                theta = rule.theta
            else:
                paired = pair_sequence_batch(source.name, records)
                streams = {m: StreamOutputs.of(s) for m, s in paired.streams.items()}
                outcomes = [
                    tracking.step(
                        {m: frame_outputs(o, i) for m, o in streams.items()},
                        {m: batch.originals[m][i] for m in streams},
                    )
                    for i in range(paired.num_frames)
                ]
                out, track = outcomes_output(rule.method.name, tracking.modalities, outcomes)
                theta = REPORTED
                emitted = out.emitted(theta)
        if all(m in paired.streams for m in FUSION_ORDER):
            conflict = stream_conflict(paired, rule.method.encoding)
        else:
            conflict = np.full(paired.num_frames, np.nan)
        acc = None
        if source.labelled:
            acc = acc_counts(out, score_candidates(out, paired), paired, theta, rule.acc_variant)
        return BatchDecisions(batch, paired, out, emitted, conflict, acc, track)

    def decide(
        self, source: PairedInput, rule: Rule, batch_size: int, tracking: DetectTrack | None = None
    ) -> Iterator[BatchDecisions]:
        """Every batch of ``batch_size`` paired frames of ``source``, decided under ``rule`` (or by
        ``tracking``, :meth:`decide_batch`); reading runs ahead in a thread."""
        for batch in prefetch(self.read(source, batch_size), depth=2):
            yield self.decide_batch(batch, source, rule, tracking)
