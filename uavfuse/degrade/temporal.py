"""Temporal corruptions: which source frame each stream shows at paired frame t, at severities 0–4.

A *frame map* of a sequence of n paired frames is int64 [n]: entry t is the index of the frame the stream
shows at t, or :data:`LOST` (−1) where it delivers no frame; the labels stay those of frame t (the scene
at t), so a map only changes what a detector sees. Severity 0 is the identity ``arange(n)``. Maps are
deterministic per (seed, sequence):
``numpy.random.default_rng([seed, crc32(sequence), crc32(modality/name)])``.

- ``visible`` / ``infrared`` ``dropout``: transmission or sensor dropouts — segments of 3–15 frames,
  placed at random until they cover ``fraction`` (0.05 / 0.1 / 0.2 / 0.35) of the sequence; each segment
  is either lost (no frame arrives) or frozen (the last frame before it repeated, a stalled decoder), with
  equal probability; a frozen segment at the start shows frame 0.
- ``both`` ``dropout``: the same segments in both streams at once (a shared link or power failure).
- ``both`` ``offset``: the streams out of sync — the visible stream lags by ``frames`` = 1 / 2 / 4 / 8
  (frame t shows visible frame max(t − k, 0)); the infrared stream is unchanged (no map).
"""

from __future__ import annotations

import zlib

import numpy as np

from uavfuse.errors import ConfigError
from uavfuse.names import MODALITIES

__all__ = ["LOST", "TEMPORAL", "frame_maps", "touched_streams"]

LOST = -1
BOTH = "both"
SEGMENT_FRAMES = (3, 15)
TEMPORAL: dict[tuple[str, str], tuple[str, tuple[float, ...]]] = {
    ("visible", "dropout"): ("fraction", (0.0, 0.05, 0.1, 0.2, 0.35)),
    ("infrared", "dropout"): ("fraction", (0.0, 0.05, 0.1, 0.2, 0.35)),
    (BOTH, "dropout"): ("fraction", (0.0, 0.05, 0.1, 0.2, 0.35)),
    (BOTH, "offset"): ("frames", (0, 1, 2, 4, 8)),
}
"""(modality or ``both``, name) → (its parameter, the parameter at severities 0–4)."""


def _dropout(n: int, fraction: float, rng: np.random.Generator) -> np.ndarray:
    frame_map = np.arange(n, dtype=np.int64)
    lost = np.zeros(n, bool)
    while lost.mean() < fraction:
        length = int(rng.integers(SEGMENT_FRAMES[0], SEGMENT_FRAMES[1] + 1))
        start = int(rng.integers(0, max(n - length, 0) + 1))
        stop = min(start + length, n)
        lost[start:stop] = True
        frame_map[start:stop] = LOST if rng.random() < 0.5 else frame_map[max(start - 1, 0)]
    return frame_map


def touched_streams(modality: str, name: str) -> tuple[str, ...]:
    """The streams whose frames the temporal corruption changes (``both`` ``offset``: visible only)."""
    if (modality, name) not in TEMPORAL:
        raise ConfigError(f"unknown temporal corruption {modality}/{name}; known: {sorted(TEMPORAL)}")
    if name == "offset":
        return ("visible",)
    return MODALITIES if modality == BOTH else (modality,)


def frame_maps(
    n_frames: int, modality: str, name: str, severity: int, *, seed: int, sequence: str
) -> dict[str, np.ndarray]:
    """The frame map (module docs) of every stream the corruption touches (:func:`touched_streams`),
    ``{modality: int64 [n]}``; a stream left out is unchanged."""
    entry = TEMPORAL.get((modality, name))
    if entry is None:
        raise ConfigError(f"unknown temporal corruption {modality}/{name}; known: {sorted(TEMPORAL)}")
    if isinstance(severity, bool) or severity not in range(len(entry[1])):
        raise ConfigError(f"corruption severity must be one of 0-{len(entry[1]) - 1}, got {severity!r}")
    streams = touched_streams(modality, name)
    level = entry[1][severity]
    if severity == 0:
        return {m: np.arange(n_frames, dtype=np.int64) for m in streams}
    rng = np.random.default_rng(
        [seed, zlib.crc32(sequence.encode()), zlib.crc32(f"{modality}/{name}".encode())]
    )
    if name == "offset":
        lagged = np.maximum(np.arange(n_frames, dtype=np.int64) - int(level), 0)
        return {"visible": lagged}
    shared = _dropout(n_frames, level, rng)
    return {m: shared.copy() for m in streams}
