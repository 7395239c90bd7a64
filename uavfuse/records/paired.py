"""Frame-aligned records of several streams: the input every fusion method consumes.

The streams' per-frame records (``uavfuse.records.schema``) are joined on ``(sequence, frame)``
with an inner join: a paired frame exists only where every stream has a record, which is the
paired length ``min(T_ir, T_rgb)`` of the reader. Streams are keyed by modality name
(``"infrared"``, ``"visible"``, …), never hard-wired to two; every array is indexed by the paired
frame, in ``(sequence, frame)`` order.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from uavfuse.errors import DatasetError
from uavfuse.records.schema import ATTRIBUTES, BOX_COLUMNS, GT_COLUMNS

if TYPE_CHECKING:
    import pandas as pd

KEY = ["sequence", "frame"]
STREAM_COLUMNS = [
    "gt_exist",
    *GT_COLUMNS,
    "detected",
    *BOX_COLUMNS,
    "objectness",
    "b_uav",
    "b_bg",
    "u",
    "sigma2",
    "frame_w",
    "frame_h",
]


@dataclass(frozen=True)
class StreamFrames:
    """One stream's values on the paired frames (N = number of paired frames).

    gt_exist bool[N]; gt_box float64[N, 4] xywh in the stream's own pixels (NaN absent);
    detected bool[N]; box float64[N, 4] (NaN when not detected); objectness float64[N] (NaN when not
    detected); belief float64[N, 2] ([uav, background]); uncertainty float64[N]; sigma2 float64[N]
    (+inf when not detected); frame_area float64[N]: the stream's original frame size w·h in pixels².
    """

    gt_exist: np.ndarray
    gt_box: np.ndarray
    detected: np.ndarray
    box: np.ndarray
    objectness: np.ndarray
    belief: np.ndarray
    uncertainty: np.ndarray
    sigma2: np.ndarray
    frame_area: np.ndarray

    def take(self, index: np.ndarray) -> StreamFrames:
        """The same stream on a subset of frames (boolean mask or integer index)."""
        return StreamFrames(**{name: getattr(self, name)[index] for name in self.__dataclass_fields__})


@dataclass(frozen=True)
class PairedFrames:
    """Streams joined frame by frame. ``sequence_id`` int64[N] indexes ``sequences``; ``frame`` int64[N];
    ``attributes`` is a per-sequence table (index = sequence name, columns TC … OC, TC_tier), or None
    when no stream carries attribute labels."""

    sequences: tuple[str, ...]
    sequence_id: np.ndarray
    frame: np.ndarray
    streams: Mapping[str, StreamFrames]
    attributes: pd.DataFrame | None

    @property
    def num_frames(self) -> int:
        return len(self.frame)

    def stream(self, modality: str) -> StreamFrames:
        if modality not in self.streams:
            raise DatasetError(f"no records for modality {modality!r}; have {sorted(self.streams)}")
        return self.streams[modality]

    def take(self, index: np.ndarray) -> PairedFrames:
        """The paired frames selected by ``index`` (mask or integer index), sequences kept as they are."""
        return PairedFrames(
            self.sequences,
            self.sequence_id[index],
            self.frame[index],
            {m: s.take(index) for m, s in self.streams.items()},
            self.attributes,
        )


def stream_frames(columns: Mapping[str, Any], suffix: str = "") -> StreamFrames:
    """One stream's :class:`StreamFrames` from its record columns (a DataFrame or ``{column: array}``),
    named ``<column><suffix>``."""
    col = lambda name: np.asarray(columns[f"{name}{suffix}"])  # noqa: E731
    cols = lambda names: np.stack([col(n).astype(np.float64) for n in names], axis=1)  # noqa: E731
    return StreamFrames(
        gt_exist=col("gt_exist").astype(bool),
        gt_box=cols(GT_COLUMNS),
        detected=col("detected").astype(bool),
        box=cols(BOX_COLUMNS),
        objectness=col("objectness").astype(np.float64),
        belief=cols(("b_uav", "b_bg")),
        uncertainty=col("u").astype(np.float64),
        sigma2=col("sigma2").astype(np.float64),
        frame_area=col("frame_w").astype(np.float64) * col("frame_h").astype(np.float64),
    )


def pair_sequence_batch(sequence: str, columns: Mapping[str, Mapping[str, Any]]) -> PairedFrames:
    """The same frames of one sequence in every stream (``{modality: record columns}``, e.g. of
    ``uavfuse.records.inference.batch_records``, each holding ``frame``) as :class:`PairedFrames`, in the
    given order: the live counterpart of :func:`pair_records`, without a join."""
    frames = [np.asarray(c["frame"], dtype=np.int64) for c in columns.values()]
    if not frames or any(not np.array_equal(f, frames[0]) for f in frames[1:]):
        raise DatasetError(f"{sequence}: the streams' batches must hold the same frames in the same order")
    return PairedFrames(
        sequences=(sequence,),
        sequence_id=np.zeros(len(frames[0]), dtype=np.int64),
        frame=frames[0],
        streams={m: stream_frames(c) for m, c in columns.items()},
        attributes=None,
    )


def _attributes(records: Mapping[str, pd.DataFrame]) -> pd.DataFrame | None:
    import pandas as pd

    columns = [*ATTRIBUTES, "TC_tier"]
    tables = [r.drop_duplicates("sequence").set_index("sequence")[columns] for r in records.values()]
    table = pd.concat(tables)
    table = table[~table.index.duplicated()]
    return None if table[list(ATTRIBUTES)].isna().all().all() else table


def pair_records(records: Mapping[str, pd.DataFrame]) -> PairedFrames:
    """Join validated per-stream records (``{modality: DataFrame}``, at least one) on (sequence, frame)."""
    import pandas as pd

    if not records:
        raise DatasetError("pair_records needs the records of at least one stream")
    joined: pd.DataFrame | None = None
    for modality, table in records.items():
        part = table[KEY + STREAM_COLUMNS].rename(columns={c: f"{c}@{modality}" for c in STREAM_COLUMNS})
        joined = part if joined is None else joined.merge(part, on=KEY, how="inner", validate="one_to_one")
    joined = joined.sort_values(KEY, kind="stable").reset_index(drop=True)
    if joined.empty:
        raise DatasetError(
            f"the records of {sorted(records)} share no (sequence, frame); wrong files paired?"
        )
    codes, sequences = pd.factorize(joined["sequence"], sort=True)
    return PairedFrames(
        sequences=tuple(str(s) for s in sequences),
        sequence_id=codes.astype(np.int64),
        frame=joined["frame"].to_numpy(np.int64),
        streams={m: stream_frames(joined, f"@{m}") for m in records},
        attributes=_attributes(records),
    )
