"""The streaming loop: paired batches → each stream's detection → the method's decisions, batch by batch.

Per batch, every stream's detector produces that stream's record columns
(:func:`uavfuse.records.inference.batch_records`, the function record inference runs), the streams are
paired without a join (:func:`uavfuse.records.paired.pair_sequence_batch`) and the method decides
(:func:`uavfuse.fusion.methods.apply_method` and ``MethodOutput.emitted``, the evaluation's code): so on
the same frames ``detect`` decides exactly what the evaluation decides from the records. With labels,
Acc is accumulated as additive per-sequence counts (:func:`uavfuse.evaluation.scoring.acc_counts`), so
memory stays constant however long the video is.

With detect-track (``tracking``, a :class:`~uavfuse.switching.loop.DetectTrack` of the same method) the
frames are decided one by one by the study's state machine, detectors and trackers, the same loop the
detect-track study runs.

Decoding and letterboxing run ahead in a thread (:func:`uavfuse.streaming.threads.prefetch`). The time
spent in the networks' forward passes is measured by forward hooks (CUDA synchronised), for the
model-only frame rate.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from uavfuse.data.stream import normalise_images
from uavfuse.detector import fold_for_inference, inference_copy
from uavfuse.evaluation.scoring import acc_counts, score_candidates
from uavfuse.fusion.methods import (
    FUSION_ORDER,
    GateFn,
    MethodOutput,
    StreamOutputs,
    apply_method,
    stream_conflict,
)
from uavfuse.metrics import AccCounts
from uavfuse.records.inference import batch_records
from uavfuse.records.paired import PairedFrames, pair_sequence_batch
from uavfuse.streaming.inputs import PairedInput
from uavfuse.streaming.reader import PairedBatch, paired_batches
from uavfuse.streaming.threads import prefetch
from uavfuse.switching.loop import DetectTrack, frame_outputs, outcomes_output

REPORTED = 0.5  # the θ at which a detect-track output's emitted frames are its reported ones


@dataclass(frozen=True)
class Rule:
    """How a paired frame is decided: the method, its λ and opinion encoding, θ_cls (None only under
    detect-track, whose thresholds replace the output gate), the gate MLP (for ``gated``) and the Acc
    variant."""

    method: str
    theta: float | None
    lam: float = 1.0
    encoding: str = "vacuous"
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


class StreamingDetector:
    """Both streams' detectors (``{modality: YOLOv5}`` with both heads; batch norm folded, on a copy
    unless ``copy`` is False: then the caller hands the networks over) on ``device``, with each stream's
    network input ``input_hw`` (H, W) and confidence threshold."""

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

    def records(self, batch: PairedBatch) -> dict[str, dict[str, np.ndarray]]:
        """Each stream's record columns of ``batch``."""
        return {
            m: batch_records(
                model,
                normalise_images(batch.images[m].to(self.device)),
                batch.meta[m],
                self.conf_thres,
            )
            for m, model in self.models.items()
        }

    def decide_batch(
        self, batch: PairedBatch, source: PairedInput, rule: Rule, tracking: DetectTrack | None = None
    ) -> BatchDecisions:
        """One batch of ``source`` decided under ``rule``, or frame by frame by ``tracking`` (detect-track
        of the same method; its reported frames are the emitted ones)."""
        track = None
        with torch.inference_mode():
            paired = pair_sequence_batch(source.name, self.records(batch))
            if tracking is None:
                gate = rule.gate if rule.method == "gated" else None
                out = apply_method(rule.method, paired, lam=rule.lam, encoding=rule.encoding, gate=gate)
                theta = rule.theta
            else:
                streams = {m: StreamOutputs.of(s) for m, s in paired.streams.items()}
                outcomes = [
                    tracking.step(
                        {m: frame_outputs(o, i) for m, o in streams.items()},
                        {m: batch.originals[m][i] for m in streams},
                    )
                    for i in range(paired.num_frames)
                ]
                out, track = outcomes_output(rule.method, tracking.modalities, outcomes)
                theta = REPORTED
        emitted = out.emitted(theta)
        if all(m in paired.streams for m in FUSION_ORDER):
            conflict = stream_conflict(paired, rule.encoding)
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
        ``tracking``, :meth:`decide_batch`)."""
        for batch in prefetch(paired_batches(source, self.input_hw, batch_size), depth=2):
            yield self.decide_batch(batch, source, rule, tracking)
