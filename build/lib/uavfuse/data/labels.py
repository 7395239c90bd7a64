"""Anti-UAV label files: ``<modality>.json`` = ``{"exist": [...], "gt_rect": [...]}`` -> arrays.

Contract of the parsed labels of one modality of one sequence with ``T`` frames:

- ``exist``: ``bool[T]``, read from JSON integers 0/1 or ``true``/``false``; any other value (``2``,
  ``0.5``, ``1.0``, ``"1"``, ``null``) is an error.
- ``boxes``: ``float64[T, 4]`` = ``[x, y, w, h]`` in that modality's own image pixels, top-left origin,
  no +1 convention. Absence is decided by ``exist`` alone: rows with ``exist == 0`` are NaN whatever the
  file holds there (the release writes ``[]``, ``[0, 0, 0, 0]`` or ``[0]``).
- a present frame needs exactly four finite numbers with ``w >= 0`` and ``h >= 0``. The release stores
  integers; floats are accepted as given. A zero width or height is kept (a degenerate box that overlaps
  nothing); negative coordinates are kept (a box partly outside the image).
- ``len(exist) == len(gt_rect)``; extra top-level keys are ignored.

Every problem raises ``DatasetError`` naming the file, the frame index where there is one, and what is
wrong. The frame count is checked against the video by the caller (``dataset``).
"""

import json
from pathlib import Path

import numpy as np

from uavfuse.errors import DatasetError

LABEL_KEYS = ("exist", "gt_rect")


def _short(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_flag(value: object) -> bool:
    return isinstance(value, bool) or (isinstance(value, int) and value in (0, 1))


def _parse_exist(values: object, path: Path) -> np.ndarray:
    if not isinstance(values, list):
        raise DatasetError(f"{path}: 'exist' must be a list of 0/1 per frame, got {type(values).__name__}")
    if not values:
        return np.zeros(0, dtype=bool)
    try:
        arr = np.asarray(values)
    except ValueError:  # ragged, e.g. a list among the flags
        arr = None
    if arr is not None and arr.ndim == 1 and arr.dtype.kind in "biu":
        bad = np.flatnonzero((arr != 0) & (arr != 1))
        if bad.size == 0:
            return arr.astype(bool)
        first = int(bad[0])
    else:
        first = next(i for i, v in enumerate(values) if not _is_flag(v))
    raise DatasetError(f"{path}: frame {first}: 'exist' value {_short(values[first])} is not 0 or 1")


def _first_bad_rect(rects: list, present: np.ndarray) -> int | None:
    """The first present frame whose entry is not a list of four real numbers, or None (error path)."""
    for i in present.tolist():
        rect = rects[i]
        if not isinstance(rect, list) or len(rect) != 4:
            return i
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in rect):
            return i
    return None


def _parse_boxes(rects: object, exist: np.ndarray, path: Path) -> np.ndarray:
    if not isinstance(rects, list):
        raise DatasetError(f"{path}: 'gt_rect' must be a list of [x, y, w, h] per frame")
    if len(rects) != exist.size:
        raise DatasetError(
            f"{path}: 'exist' has {exist.size} frames but 'gt_rect' has {len(rects)}; they must agree"
        )
    boxes = np.full((exist.size, 4), np.nan, dtype=np.float64)
    present = np.flatnonzero(exist)
    if present.size == 0:
        return boxes
    picked = [rects[i] for i in present.tolist()]
    try:
        arr = np.asarray(picked)
    except ValueError:  # ragged
        arr = None
    if arr is None or arr.shape != (present.size, 4) or arr.dtype.kind not in "iuf":
        frame = _first_bad_rect(rects, present)
        if frame is not None:
            raise DatasetError(
                f"{path}: frame {frame}: present (exist=1) but gt_rect is {_short(rects[frame])}; "
                "expected four numbers [x, y, w, h]"
            )
        try:  # every entry is four real numbers; only integers beyond int64 get here
            arr = np.asarray(picked, dtype=np.float64)
        except OverflowError as exc:
            raise DatasetError(f"{path}: a gt_rect value is too large for float64 ({exc})") from exc
    arr = arr.astype(np.float64)
    non_finite = ~np.isfinite(arr).all(axis=1)
    negative = (arr[:, 2:] < 0).any(axis=1)
    bad = np.flatnonzero(non_finite | negative)
    if bad.size:
        frame = int(present[bad[0]])
        problem = "a non-finite value" if non_finite[bad[0]] else "a negative width or height"
        raise DatasetError(f"{path}: frame {frame}: gt_rect {_short(rects[frame])} has {problem}")
    boxes[present] = arr
    return boxes


def parse_labels(data: object, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Validate decoded JSON ``data`` of label file ``path``; return ``(exist bool[T], boxes f64[T, 4])``."""
    path = Path(path)
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: top level must be an object with keys {LABEL_KEYS}")
    missing = [key for key in LABEL_KEYS if key not in data]
    if missing:
        raise DatasetError(f"{path}: missing key(s) {', '.join(map(repr, missing))}")
    exist = _parse_exist(data["exist"], path)
    return exist, _parse_boxes(data["gt_rect"], exist, path)


def read_labels(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read and validate one label file; return ``(exist bool[T], boxes float64[T, 4])``."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{path}: label file does not exist") from None
    except OSError as exc:
        raise DatasetError(f"{path}: label file cannot be read ({exc})") from exc
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise DatasetError(
            f"{path}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from exc
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path}: not a UTF-8/16/32 JSON text ({exc})") from exc
    return parse_labels(data, path)
