"""Per-frame inference records of one stream on one split: the schema, and parquet read/write.

One row per frame (unique ``(sequence, frame)``), columns in this order (:data:`COLUMNS`):

- ``sequence`` (string), ``frame`` (int64, the frame index in the sequence);
- ``gt_exist`` (bool) and ``gt_x, gt_y, gt_w, gt_h`` (float64): this modality's ground truth box,
  top-left ``x, y`` and size ``w, h`` in the modality's original pixels, NaN when absent;
- ``detected`` (bool): a detection survived post-processing (DESIGN.md §3); the rest describes the
  *selected* detection (the maximum-confidence NMS survivor):
- ``box_x, box_y, box_w, box_h`` (float64): its box, same convention as the GT, NaN if none;
- ``objectness``, ``confidence`` (= objectness × b_uav) (float64), NaN if none;
- ``evidence_uav, evidence_bg`` (float64, >= 0) and the opinion ``b_uav, b_bg, u`` (float64,
  ``b_uav + b_bg + u = 1``); a frame without detection has evidence 0 and the vacuous opinion (0, 0, 1);
- ``sigma2`` (float64): the normalised scalar spatial variance σ̂² (mean of var_x / w², var_y / h²,
  var_w / w², var_h / h², all in input pixels, so it is scale-free), +inf if none;
- ``var_x, var_y, var_w, var_h`` (float64): predicted variances of the box centre and size in original
  pixels² (input-pixel variances divided by the letterbox scale squared), NaN if none (like the box);
- ``frame_w, frame_h`` (int64): the original frame size in pixels;
- ``TC, FM, SV, LI, LR, OV, OC`` (nullable boolean) and ``TC_tier`` (nullable string: easy / mid /
  hard): the sequence's attributes, NA when the dataset ships no attribute sidecar.

Reading validates: a missing file, an unreadable file, missing columns, values that do not fit the
dtypes, nulls in required columns, duplicate frames or broken invariants raise
:class:`uavfuse.errors.DatasetError` naming the file. Extra columns are kept after the schema's.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from uavfuse.errors import DatasetError

if TYPE_CHECKING:
    import pandas as pd

RECORDS_FILE = "records.parquet"
ATTRIBUTES = ("TC", "FM", "SV", "LI", "LR", "OV", "OC")
GT_COLUMNS = ("gt_x", "gt_y", "gt_w", "gt_h")
BOX_COLUMNS = ("box_x", "box_y", "box_w", "box_h")
VAR_COLUMNS = ("var_x", "var_y", "var_w", "var_h")

COLUMNS: dict[str, str] = {
    "sequence": "string",
    "frame": "int64",
    "gt_exist": "bool",
    **dict.fromkeys(GT_COLUMNS, "float64"),
    "detected": "bool",
    **dict.fromkeys(BOX_COLUMNS, "float64"),
    "objectness": "float64",
    "confidence": "float64",
    "evidence_uav": "float64",
    "evidence_bg": "float64",
    "b_uav": "float64",
    "b_bg": "float64",
    "u": "float64",
    "sigma2": "float64",
    **dict.fromkeys(VAR_COLUMNS, "float64"),
    "frame_w": "int64",
    "frame_h": "int64",
    **dict.fromkeys(ATTRIBUTES, "boolean"),
    "TC_tier": "string",
}

# Columns that may never be null / NaN.
REQUIRED = ("sequence", "frame", "gt_exist", "detected", "evidence_uav", "evidence_bg", "b_uav", "b_bg", "u")
REQUIRED += ("sigma2", "frame_w", "frame_h")
MASS_TOLERANCE = 1e-4
TC_TIERS = ("easy", "mid", "hard")


def validate_records(frame: pd.DataFrame, source: str | Path) -> pd.DataFrame:
    """Return ``frame`` with the schema's dtypes and column order (extras last), or raise DatasetError
    naming ``source`` (a file name or a description) and what is wrong."""
    import pandas as pd

    missing = [c for c in COLUMNS if c not in frame.columns]
    if missing:
        raise DatasetError(f"{source}: records lack columns {missing}")
    out = pd.DataFrame(index=pd.RangeIndex(len(frame)))
    for col, dtype in COLUMNS.items():
        values = frame[col].reset_index(drop=True)
        if dtype in ("int64", "bool") and values.isna().any():
            raise DatasetError(f"{source}: column {col!r} has missing values")
        try:
            out[col] = values.astype(dtype)
        except (TypeError, ValueError) as err:
            raise DatasetError(f"{source}: column {col!r} does not hold {dtype} values ({err})") from err
    for col in frame.columns:
        if col not in COLUMNS:
            out[col] = frame[col].to_numpy()
    _check_invariants(out, source)
    return out


def _check_invariants(df: pd.DataFrame, source: str | Path) -> None:
    for col in REQUIRED:
        if df[col].isna().any():
            raise DatasetError(f"{source}: column {col!r} has missing values")
    if df.duplicated(["sequence", "frame"]).any():
        first = df.loc[df.duplicated(["sequence", "frame"]), ["sequence", "frame"]].iloc[0].tolist()
        raise DatasetError(f"{source}: duplicate record for (sequence, frame) = {tuple(first)}")
    mass = df["b_uav"] + df["b_bg"] + df["u"]
    bad = (np.abs(mass - 1.0) > MASS_TOLERANCE) | (df[["b_uav", "b_bg", "u"]] < -MASS_TOLERANCE).any(axis=1)
    if bad.any():
        raise DatasetError(f"{source}: {int(bad.sum())} rows break b_uav + b_bg + u = 1 with masses >= 0")
    if (df[["evidence_uav", "evidence_bg"]] < 0).to_numpy().any():
        raise DatasetError(f"{source}: negative evidence")
    if not _known_exactly_where(df, BOX_COLUMNS, df["detected"]):
        raise DatasetError(f"{source}: box columns must be finite on detected frames and NaN elsewhere")
    if not _known_exactly_where(df, VAR_COLUMNS, df["detected"]):
        raise DatasetError(f"{source}: var columns must be finite on detected frames and NaN elsewhere")
    if not _known_exactly_where(df, GT_COLUMNS, df["gt_exist"]):
        raise DatasetError(f"{source}: gt columns must be finite where gt_exist is true and NaN elsewhere")
    if (np.isinf(df["sigma2"]) == df["detected"]).any():
        raise DatasetError(f"{source}: sigma2 must be +inf exactly on frames without detection")
    tiers = df["TC_tier"].dropna()
    if not tiers.isin(TC_TIERS).all():
        raise DatasetError(
            f"{source}: TC_tier values must be in {TC_TIERS}, got {sorted(set(tiers) - set(TC_TIERS))}"
        )


def _known_exactly_where(df: pd.DataFrame, columns: tuple[str, ...], flag: pd.Series) -> bool:
    """True iff every one of ``columns`` is finite on rows where ``flag`` holds and NaN on the others."""
    values = df[list(columns)].to_numpy()
    flag = flag.to_numpy()
    return bool(np.isfinite(values[flag]).all() and np.isnan(values[~flag]).all())


def write_records(frame: pd.DataFrame, path: str | Path) -> Path:
    """Validate and write ``frame`` as parquet at ``path`` (atomically: temp name, then rename)."""
    path = Path(path)
    table = validate_records(frame, path)
    tmp = path.with_name(f".{path.name}.tmp")
    table.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return path


def read_records(path: str | Path) -> pd.DataFrame:
    """Read and validate a records parquet file (see module docs); a folder means its ``records.parquet``."""
    import pandas as pd

    path = Path(path)
    if path.is_dir():
        path = path / RECORDS_FILE
    if not path.is_file():
        raise DatasetError(f"{path}: records file not found")
    try:
        frame = pd.read_parquet(path)
    except Exception as err:  # pyarrow raises several unrelated types for a corrupt file
        raise DatasetError(f"{path}: not a readable parquet file ({err})") from err
    return validate_records(frame, path)
