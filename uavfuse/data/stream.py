"""Network-input preprocessing and sequential streaming of a split's frames for inference.

Preprocessing (shared with the training/validation loaders in ``uavfuse.data.datamodule``): a frame
(H×W×3 uint8 RGB) is letterboxed to the modality's input size (``uavfuse.data.letterbox``,
grey 114 padding) and moved channels first (:func:`to_image_tensor`, uint8 [3, H', W']); the consumer
normalises the batch on its device (:func:`normalise_images`: ``(x / 255 − mean) / std`` with the
ImageNet statistics, float32), as the reference YOLOv5 does: uint8 batches are a quarter of the bytes
to collate, pass between processes and copy to a GPU.

Batch format (``iter_split_batches``, ``iter_split_views`` and the validation loader): a dict with
``images`` uint8 [B, 3, H', W'] and ``meta``, a dict of per-image columns:

- ``sequence``: list[str] of sequence names; ``frame``: int64[B] paired frame index;
- ``orig_size``: int64[B, 2] ``(W, H)`` of the original frame;
- ``ratio``: float64[B, 2] ``(r_w, r_h)`` and ``pad``: int64[B, 2] ``(left, top)`` as returned by
  ``letterbox``, so ``scale_boxes_to_original(boxes, ratio, pad)`` maps network-input boxes back exactly;
- ``gt_exist``: bool[B]; ``gt_box``: float64[B, 4] ``[x, y, w, h]`` top-left in original pixels
  (the label as read, NaN where absent);
- ``lost`` (``iter_split_batches`` only): bool[B], the stream delivered no frame there (a corruption's
  dropout, see ``uavfuse.degrade``); its image is all zeros and its record is the no-detection record.

Meta columns are NumPy arrays on purpose: Lightning moves only tensors to the accelerator, so the
bookkeeping stays on the host in float64.
"""

from __future__ import annotations

import collections.abc
import itertools
from collections.abc import Callable, Iterable, Iterator
from numbers import Integral

import numpy as np
import torch

from uavfuse.data.dataset import AntiUAVDataset, Sequence, check_modality
from uavfuse.data.letterbox import letterbox, letterbox_geometry
from uavfuse.data.sampling import sampled_frames
from uavfuse.errors import ConfigError, DatasetError

__all__ = [
    "DEFAULT_IMG_SIZE",
    "FrameSource",
    "frame_batch",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "iter_split_batches",
    "iter_split_views",
    "normalise_images",
    "resolve_img_size",
    "to_image_tensor",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DEFAULT_IMG_SIZE = {"infrared": (512, 640), "visible": (640, 640)}
"""Network input (H, W) per modality (DESIGN.md §3): thermal native 640×512, RGB resized to 640×640."""

# (x / 255 - mean) / std = x * _SCALE - _OFFSET, per channel, computed in float64 and stored as float32
_SCALE = torch.tensor(1.0 / (255.0 * np.asarray(IMAGENET_STD)), dtype=torch.float32)[:, None, None]
_OFFSET = torch.tensor(np.asarray(IMAGENET_MEAN) / np.asarray(IMAGENET_STD), dtype=torch.float32)[
    :, None, None
]


FrameSource = Callable[..., Iterable[np.ndarray | None]]
"""``(sequence, modality, k, decoded=None)`` → that modality's frames ``0, k, 2k, … < seq.num_frames`` as
its detector is shown them (H×W×3 uint8 RGB, None where the stream delivers no frame); ``decoded``, when
given, iterates the recorded frames ``0, k, 2k, …`` already decoded (shared by several views of one
stream), which a source that transforms each recorded frame uses instead of decoding them again; e.g.
``uavfuse.degrade.Degradation.frames``."""


def clean_frames(
    seq: Sequence, modality: str, frame_stride: int, decoded: Iterator[np.ndarray] | None = None
) -> Iterator[np.ndarray]:
    """The :data:`FrameSource` of the recorded frames themselves."""
    return seq.frames(modality, 0, seq.num_frames, frame_stride) if decoded is None else decoded


def resolve_img_size(modality: str, img_size: tuple[int, int] | list[int] | None) -> tuple[int, int]:
    """(H, W) of the network input: ``img_size`` if given (two positive ints), else the modality default."""
    check_modality(modality)
    if img_size is None:
        return DEFAULT_IMG_SIZE[modality]
    listed = isinstance(img_size, collections.abc.Sequence) and not isinstance(img_size, str)
    values = list(img_size) if listed else []  # a list, a tuple or an OmegaConf ListConfig
    if len(values) != 2 or not all(
        isinstance(v, Integral) and not isinstance(v, bool) and v >= 1 for v in values
    ):
        raise ConfigError(f"img_size must be two positive ints (H, W), got {img_size!r}")
    return int(values[0]), int(values[1])


def to_image_tensor(images: np.ndarray) -> torch.Tensor:
    """uint8 RGB [H, W, 3] or [B, H, W, 3] → uint8 [3, H, W] or [B, 3, H, W] (channels first, contiguous)."""
    if images.dtype != np.uint8 or images.ndim not in (3, 4) or images.shape[-1] != 3:
        raise ValueError(f"expected uint8 [..., H, W, 3] images, got {images.dtype} {images.shape}")
    return torch.from_numpy(np.ascontiguousarray(np.moveaxis(images, -1, -3)))


def normalise_images(images: torch.Tensor) -> torch.Tensor:
    """uint8 RGB [..., 3, H, W] → the network input: ImageNet-normalised float32, on the same device."""
    if images.dtype != torch.uint8 or images.ndim < 3 or images.shape[-3] != 3:
        raise ValueError(f"expected uint8 [..., 3, H, W] images, got {images.dtype} {tuple(images.shape)}")
    x = images.float()
    x.mul_(_SCALE.to(x.device))
    return x.sub_(_OFFSET.to(x.device))


def frame_batch(images: np.ndarray, rows: list[tuple]) -> dict:
    """The batch (format: module doc) of letterboxed ``images`` uint8 [B, H', W', 3] and one row per image:
    ``(sequence, frame, orig_size (W, H), ratio, pad, gt_exist, gt_box, lost)``."""
    count = len(rows)
    names, frames, sizes, ratios, pads, exist, boxes, lost = zip(*rows, strict=True)
    return {
        "images": to_image_tensor(images),
        "meta": {
            "sequence": list(names),
            "frame": np.asarray(frames, dtype=np.int64),
            "orig_size": np.asarray(sizes, dtype=np.int64).reshape(count, 2),
            "ratio": np.asarray(ratios, dtype=np.float64).reshape(count, 2),
            "pad": np.asarray(pads, dtype=np.int64).reshape(count, 2),
            "gt_exist": np.asarray(exist, dtype=bool),
            "gt_box": np.asarray(boxes, dtype=np.float64).reshape(count, 4),
            "lost": np.asarray(lost, dtype=bool),
        },
    }


def iter_split_batches(
    dataset: AntiUAVDataset,
    modality: str,
    *,
    img_size: tuple[int, int],
    batch_size: int,
    frame_stride: int = 1,
    source: FrameSource = clean_frames,
) -> Iterator[dict]:
    """Yield batches (format: module doc) of every sequence's frames ``0, k, 2k, ... < seq.num_frames``
    as ``source`` shows them (default: the recorded frames): :func:`iter_split_views` of one view."""
    for (batch,) in iter_split_views(
        dataset,
        modality,
        img_size=img_size,
        batch_size=batch_size,
        frame_stride=frame_stride,
        sources=[source],
    ):
        yield batch


def iter_split_views(
    dataset: AntiUAVDataset,
    modality: str,
    *,
    img_size: tuple[int, int],
    batch_size: int,
    frame_stride: int,
    sources: collections.abc.Sequence[FrameSource],
) -> Iterator[list[dict]]:
    """Yield, per batch of frames, one batch (format: module doc) per source: every sequence's frames
    ``0, k, 2k, ... < seq.num_frames`` as each source shows them, the recorded frames decoded once for
    all of them (each source's ``decoded``). Pass together only sources that all read ``decoded`` (or a
    single one that may not): a copy nobody reads would keep every decoded frame of its sequence.

    Sequences in dataset order, frames ascending, each exactly once; each video is decoded sequentially
    (``seq.frames``) and at most one batch of frames per source is held, so memory does not grow with
    sequence length. Batches are filled across sequence boundaries (only the last one may be short); use
    ``meta["sequence"]`` to split per sequence. Raises DatasetError if a stream yields fewer frames than
    its header promised.
    """
    check_modality(modality)
    height, width = resolve_img_size(modality, img_size)
    if isinstance(batch_size, bool) or batch_size < 1:
        raise ConfigError(f"batch_size must be >= 1, got {batch_size!r}")
    buffers = [np.empty((batch_size, height, width, 3), dtype=np.uint8) for _ in sources]
    rows: list[list[tuple]] = [[] for _ in sources]

    def flush() -> list[dict]:
        batches = [frame_batch(buffer[: len(r)], r) for buffer, r in zip(buffers, rows, strict=True)]
        for r in rows:
            r.clear()
        return batches

    for seq in dataset:
        track = seq.track(modality)
        wanted = sampled_frames(seq.num_frames, frame_stride)
        copies = itertools.tee(clean_frames(seq, modality, frame_stride), len(sources))
        shown = [
            source(seq, modality, frame_stride, copy) for source, copy in zip(sources, copies, strict=True)
        ]
        decoded = 0
        for t, frames in zip(wanted, zip(*shown, strict=False), strict=False):
            for buffer, r, frame in zip(buffers, rows, frames, strict=True):
                if (
                    frame is None
                ):  # no frame arrived: a blank input, flagged, in the recorded frame's geometry
                    size = track.frame_size
                    _, ratio, pad, _ = letterbox_geometry(size, (height, width))
                    buffer[len(r)] = 0
                else:
                    size = frame.shape[1::-1]
                    buffer[len(r)], ratio, pad = letterbox(frame, (height, width), auto=False)
                r.append((seq.name, t, size, ratio, pad, track.exist[t], track.boxes[t], frame is None))
            decoded += 1
            if len(rows[0]) == batch_size:
                yield flush()
        if decoded != wanted.size:
            raise DatasetError(
                f"{track.stream.path}: yielded {decoded} of the {wanted.size} frames expected "
                f"(stride {frame_stride}, {seq.num_frames} paired frames)"
            )
    if rows[0]:
        yield flush()
