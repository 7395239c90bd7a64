"""Records under a temporal corruption, read off the clean records: exact, without running the detector.

A temporal corruption (:mod:`uavfuse.degrade.temporal`) changes only *which* frame a stream shows at paired
frame t (its frame map's entry ``map[t]``), or that it shows none (:data:`~uavfuse.degrade.LOST`). The
detector sees no time, so its output at t is its output on frame ``map[t]``: the record at t takes the
detection columns (:data:`DETECTION_COLUMNS`) of the clean record of frame ``map[t]`` and keeps frame t's
own columns (frame index, ground truth, frame size, attributes: the scene at t), and a lost frame gets the
no-detection record (:data:`NO_DETECTION`, the vacuous opinion). This needs the clean record of every frame
a map can name, i.e. clean records of every frame of every sequence.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uavfuse.degrade import LOST, Degradation, frame_maps
from uavfuse.errors import DatasetError
from uavfuse.records.schema import BOX_COLUMNS, VAR_COLUMNS

if TYPE_CHECKING:
    import pandas as pd

DETECTION_COLUMNS = (
    "detected",
    *BOX_COLUMNS,
    "objectness",
    "confidence",
    "evidence_uav",
    "evidence_bg",
    "b_uav",
    "b_bg",
    "u",
    "sigma2",
    *VAR_COLUMNS,
)
"""The record columns that describe what the detector reported (the rest describe the frame)."""
NO_DETECTION = {
    "detected": False,
    **dict.fromkeys(BOX_COLUMNS, np.nan),
    "objectness": np.nan,
    "confidence": np.nan,
    "evidence_uav": 0.0,
    "evidence_bg": 0.0,
    "b_uav": 0.0,
    "b_bg": 0.0,
    "u": 1.0,
    "sigma2": np.inf,
    **dict.fromkeys(VAR_COLUMNS, np.nan),
}
"""The record of a frame without detection (:mod:`uavfuse.records.schema`), as a stream that delivered no
frame reports it."""


def shown_records(
    clean: pd.DataFrame, degradation: Degradation, modality: str, frame_stride: int, source: str
) -> pd.DataFrame:
    """The records of ``modality`` under the temporal ``degradation`` at frames 0, k, 2k, … (k =
    ``frame_stride``) of every sequence, from ``clean``: validated records of every frame of each
    sequence (frames 0 … n − 1, n the sequence's paired frames; DatasetError naming ``source`` otherwise)."""
    if degradation.per_frame:
        raise ValueError(f"{degradation.label} is a per-frame corruption: its records need the detector")
    clean = clean.sort_values(["sequence", "frame"], kind="stable").reset_index(drop=True)
    if clean.empty:
        return clean
    sequences = clean["sequence"].to_numpy(dtype=object)
    starts = np.flatnonzero(np.r_[True, sequences[1:] != sequences[:-1]])
    lengths = np.diff(np.r_[starts, len(clean)])
    frames = clean["frame"].to_numpy()
    if not np.array_equal(frames, np.arange(len(clean)) - np.repeat(starts, lengths)):
        raise DatasetError(f"{source}: the clean records skip frames; a frame map needs every frame")
    rows, sources = [], []
    for start, n, name in zip(starts, lengths, sequences[starts], strict=True):
        shown = frame_maps(
            int(n),
            degradation.scope,
            degradation.name,
            degradation.severity,
            seed=degradation.seed,
            sequence=str(name),
        )
        picked = np.arange(0, n, frame_stride)
        src = shown.get(modality, np.arange(n))[picked]
        rows.append(start + picked)
        sources.append(np.where(src == LOST, -1, start + src))
    rows, sources = np.concatenate(rows), np.concatenate(sources)
    out = clean.iloc[rows].reset_index(drop=True)
    lost = sources < 0
    detection = clean.iloc[np.where(lost, 0, sources)][list(DETECTION_COLUMNS)].reset_index(drop=True)
    for column, empty in NO_DETECTION.items():
        out[column] = detection[column].where(~lost, empty)
    return out
