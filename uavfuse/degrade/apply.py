"""One stream's frames under a corruption, streamed: what its detector sees at each paired frame t.

``degrade_frames`` takes a sequence's frames of one modality in order (H×W×3 uint8 RGB, e.g.
``Sequence.frames``) and yields the frames the detector is shown instead:

- a per-frame corruption (``(modality, name)`` of :data:`~uavfuse.degrade.corruptions.CORRUPTIONS`) of
  this stream: :func:`~uavfuse.degrade.corruptions.corrupt` of frame t, with frame t's target box;
- a temporal one (``(modality or "both", name)`` of :data:`~uavfuse.degrade.temporal.TEMPORAL`) that
  touches this stream: the frame its frame map names (a black frame for −1);
- anything else (a corruption of the other stream, or severity 0): the frames themselves, unchanged.

A frame map only points back in time, so the frames are read once, in order; a frame is kept only until
the last paired frame that shows it, so memory stays bounded by the frames a freeze or lag still needs
(at most the offset plus one, or one per frozen segment), whatever the sequence's length.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from uavfuse.degrade.corruptions import CORRUPTIONS, corrupt
from uavfuse.degrade.temporal import BLACK, TEMPORAL, frame_maps
from uavfuse.errors import ConfigError

__all__ = ["degrade_frames"]


def degrade_frames(
    frames: Iterable[np.ndarray],
    boxes: np.ndarray,
    modality: str,
    corruption: tuple[str, str],
    severity: int,
    *,
    seed: int,
    sequence: str,
) -> Iterator[np.ndarray]:
    """The frames of ``modality`` shown under ``corruption`` = (scope, name) at ``severity`` (module docs);
    ``boxes`` float [n, 4] ``[x, y, w, h]`` per paired frame in this stream's pixels, NaN where the target
    is absent, with n the number of frames ``frames`` yields."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if corruption in CORRUPTIONS:
        if corruption[0] != modality or severity == 0:
            yield from frames
            return
        for t, frame in enumerate(frames):
            box = None if np.isnan(boxes[t]).any() else boxes[t]
            yield corrupt(
                frame, modality, corruption[1], severity, seed=seed, sequence=sequence, frame=t, box=box
            )
        return
    if corruption not in TEMPORAL:
        raise ConfigError(f"unknown corruption {corruption[0]}/{corruption[1]}")
    maps = frame_maps(len(boxes), *corruption, severity, seed=seed, sequence=sequence)
    if modality not in maps or severity == 0:
        yield from frames
        return
    shown = maps[modality]
    last_use = {int(src): t for t, src in enumerate(shown) if src != BLACK}  # the last t that shows src
    kept: dict[int, np.ndarray] = {}
    for t, frame in enumerate(frames):
        if last_use.get(t, -1) >= t:
            kept[t] = frame
        src = int(shown[t])
        yield np.zeros_like(frame) if src == BLACK else kept[src]
        for done in [k for k in kept if last_use[k] <= t]:
            del kept[done]
