"""Paired frames of a :class:`~uavfuse.streaming.inputs.PairedInput` in small batches, for the detectors.

Frame ``t`` of every stream is decoded (``uavfuse.data.video.iter_frames``, one frame at a time),
letterboxed to that stream's network input (``uavfuse.data.letterbox``, as record inference does) and
batched in the format of :mod:`uavfuse.data.stream` (:func:`~uavfuse.data.stream.frame_batch`), so the
detectors see exactly what the evaluation's records saw. The original frames travel along for drawing.
At most one batch is held, so memory does not grow with the video's length; a stream that ends before
its header's frame count is a DatasetError naming its file.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import NamedTuple

import numpy as np
import torch

from uavfuse.data.letterbox import letterbox
from uavfuse.data.stream import frame_batch
from uavfuse.data.video import iter_frames
from uavfuse.streaming.inputs import PairedInput, StreamInput


class PairedBatch(NamedTuple):
    """B consecutive paired frames: ``frames`` int64 [B]; per modality the ``originals`` (H×W×3 uint8
    RGB, the stream's own size), the letterboxed ``images`` uint8 [B, 3, H', W'] and the batch ``meta``
    (format of :mod:`uavfuse.data.stream`, labels as read or absent)."""

    frames: np.ndarray
    originals: Mapping[str, list[np.ndarray]]
    images: Mapping[str, torch.Tensor]
    meta: Mapping[str, dict]


def _labels(stream: StreamInput, t: int) -> tuple[bool, np.ndarray]:
    if stream.exist is None:
        return False, np.full(4, np.nan)
    return bool(stream.exist[t]), stream.boxes[t]


def paired_batches(
    source: PairedInput, input_hw: Mapping[str, tuple[int, int]], batch_size: int
) -> Iterator[PairedBatch]:
    """Batches of ``batch_size`` paired frames (the last may be short) over ``source.num_frames``, for the
    streams of ``input_hw`` (``{modality: (H, W)}``, each a stream of ``source``)."""
    modalities = tuple(input_hw)
    decoders = {m: iter_frames(source.streams[m].info, 0, source.num_frames) for m in modalities}
    originals: dict[str, list[np.ndarray]] = {m: [] for m in modalities}
    rows: dict[str, list[tuple]] = {m: [] for m in modalities}
    boxed: dict[str, list[np.ndarray]] = {m: [] for m in modalities}

    def flush() -> PairedBatch:
        batches = {m: frame_batch(np.stack(boxed[m]), rows[m]) for m in modalities}
        batch = PairedBatch(
            frames=batches[modalities[0]]["meta"]["frame"],
            originals={m: list(originals[m]) for m in modalities},
            images={m: b["images"] for m, b in batches.items()},
            meta={m: b["meta"] for m, b in batches.items()},
        )
        for parts in (originals, rows, boxed):
            for part in parts.values():
                part.clear()
        return batch

    try:
        for t in range(source.num_frames):
            for m in modalities:
                frame = next(decoders[m])  # a short stream raises DatasetError itself
                image, ratio, pad = letterbox(frame, input_hw[m], auto=False)
                exist, box = _labels(source.streams[m], t)
                originals[m].append(frame)
                boxed[m].append(image)
                rows[m].append((source.name, t, frame.shape[1::-1], ratio, pad, exist, box, False))
            if len(rows[modalities[0]]) == batch_size:
                yield flush()
        if rows[modalities[0]]:
            yield flush()
    finally:
        for decoder in decoders.values():
            decoder.close()
