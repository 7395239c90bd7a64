"""Which frames of a split a training or validation pass uses: a flat (sequence, frame) index per modality.

Per sequence the candidate frames are the paired indices ``0, k, 2k, ... < seq.num_frames``
(``k = frame_stride``, the same rule for train and val). With ``max_frames_per_sequence = n`` and more
than n candidates, n of them are kept, evenly spaced over the sequence (candidate positions
``round(linspace(0, C − 1, n))``, which are distinct since C > n), so the subset is deterministic and
spans the whole sequence instead of its start. Frames where the target is absent stay in the index (they
are the negatives); their boxes are NaN.

The index carries that modality's labels for the sampled frames, so a torch Dataset built on it needs no
label look-ups in its workers and pickles as a few NumPy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uavfuse.data.dataset import AntiUAVDataset, check_modality
from uavfuse.errors import ConfigError

__all__ = ["FrameIndex", "build_frame_index", "sampled_frames"]


def sampled_frames(num_frames: int, frame_stride: int = 1, max_frames: int | None = None) -> np.ndarray:
    """Sorted int64 frame indices of one sequence of ``num_frames`` paired frames (rule: module doc)."""
    if isinstance(frame_stride, bool) or not isinstance(frame_stride, int | np.integer) or frame_stride < 1:
        raise ConfigError(f"frame_stride must be an int >= 1, got {frame_stride!r}")
    if max_frames is not None and (isinstance(max_frames, bool) or max_frames < 1):
        raise ConfigError(f"max_frames_per_sequence must be None or >= 1, got {max_frames!r}")
    candidates = np.arange(0, max(num_frames, 0), frame_stride, dtype=np.int64)
    if max_frames is None or candidates.size <= max_frames:
        return candidates
    positions = np.round(np.linspace(0, candidates.size - 1, max_frames)).astype(np.int64)
    return candidates[positions]


@dataclass(frozen=True, eq=False)
class FrameIndex:
    """Sampled frames of one modality of one split, flat over sequences (dataset order, frames ascending).

    ``seq`` int64[N]: position of the frame's sequence in ``names`` (= in the dataset);
    ``frame`` int64[N]: paired frame index; ``exist`` bool[N]; ``boxes`` float64[N, 4] ``[x, y, w, h]``
    top-left in that modality's original pixels, NaN where absent; ``frame_size`` int64[S, 2] ``(W, H)``
    per sequence.
    """

    modality: str
    names: tuple[str, ...]
    seq: np.ndarray
    frame: np.ndarray
    exist: np.ndarray
    boxes: np.ndarray
    frame_size: np.ndarray

    def __len__(self) -> int:
        return int(self.frame.size)


def build_frame_index(
    dataset: AntiUAVDataset,
    modality: str,
    *,
    frame_stride: int = 1,
    max_frames_per_sequence: int | None = None,
) -> FrameIndex:
    """Index the sampled frames of every sequence of ``dataset`` for ``modality`` (reads labels only)."""
    check_modality(modality)
    seqs, frames, exist, boxes, sizes = [], [], [], [], []
    for position, seq in enumerate(dataset):
        track = seq.track(modality)
        picked = sampled_frames(seq.num_frames, frame_stride, max_frames_per_sequence)
        seqs.append(np.full(picked.size, position, dtype=np.int64))
        frames.append(picked)
        exist.append(np.asarray(track.exist, dtype=bool)[picked])
        boxes.append(np.asarray(track.boxes, dtype=np.float64)[picked])
        sizes.append(track.frame_size)
    return FrameIndex(
        modality=modality,
        names=tuple(seq.name for seq in dataset),
        seq=np.concatenate(seqs),
        frame=np.concatenate(frames),
        exist=np.concatenate(exist),
        boxes=np.concatenate(boxes).reshape(-1, 4),
        frame_size=np.asarray(sizes, dtype=np.int64).reshape(-1, 2),
    )
