"""One stream's frames under a corruption, streamed: what its detector sees at each paired frame t.

:class:`Degradation` names a corruption at a severity under a seed and streams a sequence's frames of one
modality as the detector is shown them (:meth:`Degradation.frames`, the frame source of
:func:`uavfuse.data.stream.iter_split_batches`). :func:`degrade_frames` is its core over a sequence's
frames in order (H×W×3 uint8 RGB, e.g. ``Sequence.frames``):

- a per-frame corruption (``(modality, name)`` of :data:`~uavfuse.degrade.corruptions.CORRUPTIONS`) of
  this stream: :func:`~uavfuse.degrade.corruptions.corrupt` of frame t, with frame t's target box;
- a temporal one (``(modality or "both", name)`` of :data:`~uavfuse.degrade.temporal.TEMPORAL`) that
  touches this stream: the frame its frame map names, or None where the map says :data:`LOST` (the
  stream delivered no frame: its record is the no-detection record, the vacuous opinion);
- anything else (a corruption of the other stream, or severity 0): the frames themselves, unchanged.

A frame map only points back in time, so the frames are read once, in order; a frame is kept only until
the last paired frame that shows it, so memory stays bounded by the frames a freeze or lag still needs
(at most the offset plus one, or one per frozen segment), whatever the sequence's length.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavfuse.degrade.corruptions import CORRUPTIONS, SEVERITIES, corrupt
from uavfuse.degrade.temporal import BOTH, LOST, TEMPORAL, frame_maps, touched_streams
from uavfuse.errors import ConfigError

__all__ = ["Degradation", "degrade_frames"]


KNOWN = frozenset({*CORRUPTIONS, *TEMPORAL})
"""Every (scope, name): the per-frame corruptions and the temporal ones."""
SCOPES = ("visible", "infrared", BOTH)
"""Where a corruption applies: one modality's frames, or both (the scopes of :data:`KNOWN`)."""


def known_names(scope: str | None = None) -> list[str]:
    """``scope/name`` of every known corruption (or the names of one scope's), sorted, for error messages."""
    if scope is None:
        return sorted(f"{s}/{n}" for s, n in KNOWN)
    return sorted(n for s, n in KNOWN if s == scope)


def check_corruption(corruption: tuple[str, str], severity: int) -> None:
    """ConfigError unless ``corruption`` = (scope, name) is known and ``severity`` is one of 0–4."""
    if corruption not in KNOWN:
        raise ConfigError(f"unknown corruption {corruption[0]}/{corruption[1]}; known: {known_names()}")
    if isinstance(severity, bool) or severity not in SEVERITIES:
        raise ConfigError(f"corruption severity must be one of {SEVERITIES}, got {severity!r}")


def degrade_frames(
    frames: Iterable[np.ndarray],
    boxes: np.ndarray,
    modality: str,
    corruption: tuple[str, str],
    severity: int,
    *,
    seed: int,
    sequence: str,
) -> Iterator[np.ndarray | None]:
    """The frames of ``modality`` shown under ``corruption`` = (scope, name) at ``severity`` (module docs),
    None for a lost frame; ``boxes`` float [n, 4] ``[x, y, w, h]`` per paired frame in this stream's
    pixels, NaN where the target is absent, with n the number of frames ``frames`` yields."""
    check_corruption(corruption, severity)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if corruption in CORRUPTIONS:
        if corruption[0] != modality or severity == 0:
            yield from frames
            return
        yield from _corrupt_each(
            frames, itertools.count(), boxes, modality, corruption[1], severity, seed, sequence
        )
        return
    maps = frame_maps(len(boxes), *corruption, severity, seed=seed, sequence=sequence)
    if modality not in maps or severity == 0:
        yield from frames
        return
    shown = maps[modality]
    last_use = {int(src): t for t, src in enumerate(shown) if src != LOST}  # the last t that shows src
    kept: dict[int, np.ndarray] = {}
    for t, frame in enumerate(frames):
        if last_use.get(t, -1) >= t:
            kept[t] = frame
        src = int(shown[t])
        yield None if src == LOST else kept[src]
        for done in [k for k in kept if last_use[k] <= t]:
            del kept[done]


def _corrupt_each(frames, indices, boxes, modality, name, severity, seed, sequence):
    """:func:`corrupt` of each frame at its paired index (``indices``, in step with ``frames``)."""
    for t, frame in zip(indices, frames, strict=False):
        box = None if np.isnan(boxes[t]).any() else boxes[t]
        yield corrupt(frame, modality, name, severity, seed=seed, sequence=sequence, frame=t, box=box)


@dataclass(frozen=True)
class Degradation:
    """``scope``/``name`` (a per-frame corruption of :data:`CORRUPTIONS` or a temporal one of
    :data:`TEMPORAL`) at ``severity`` 0–4, its randomness drawn from ``seed`` (the study seed)."""

    scope: str
    name: str
    severity: int
    seed: int

    def __post_init__(self) -> None:
        check_corruption((self.scope, self.name), self.severity)

    @property
    def label(self) -> str:
        return f"{self.scope}/{self.name} s{self.severity}"

    @property
    def per_frame(self) -> bool:
        return (self.scope, self.name) in CORRUPTIONS

    def touches(self, modality: str) -> bool:
        """Whether this changes what ``modality``'s detector sees (never at severity 0)."""
        if self.severity == 0:
            return False
        if self.per_frame:
            return self.scope == modality
        return modality in touched_streams(self.scope, self.name)

    def key(self) -> dict[str, Any]:
        """What a records artifact made under this degradation depends on (with the clean key)."""
        return {"scope": self.scope, "name": self.name, "severity": self.severity, "seed": self.seed}

    def frames(
        self, seq: Any, modality: str, frame_stride: int, decoded: Iterator[np.ndarray] | None = None
    ) -> Iterator[np.ndarray | None]:
        """The frames ``0, k, 2k, … < seq.num_frames`` (k = ``frame_stride``) of ``modality`` of ``seq`` (a
        :class:`uavfuse.data.dataset.Sequence`) as shown under this degradation (None: lost); a per-frame
        corruption (or one that does not touch ``modality``) reads the recorded frames from ``decoded``
        when given (the frames ``0, k, 2k, …``, already decoded); a temporal one decodes every frame
        itself."""
        n = seq.num_frames
        sampled = seq.frames(modality, 0, n, frame_stride) if decoded is None else decoded
        if not self.touches(modality):
            yield from sampled
            return
        boxes = seq.track(modality).boxes[:n]
        if self.per_frame:  # only the sampled frames are decoded; frame t's randomness is its own
            yield from _corrupt_each(
                sampled,
                range(0, n, frame_stride),
                boxes,
                modality,
                self.name,
                self.severity,
                self.seed,
                seq.name,
            )
            return
        shown = degrade_frames(
            seq.frames(modality, 0, n),
            boxes,
            modality,
            (self.scope, self.name),
            self.severity,
            seed=self.seed,
            sequence=seq.name,
        )  # a frame map needs every frame in order
        yield from itertools.islice(shown, 0, None, frame_stride)
