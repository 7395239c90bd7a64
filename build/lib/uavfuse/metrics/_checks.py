"""Input validation shared by the metric modules (numpy arrays in, ``ValueError`` out).

``uavfuse.metrics`` imports nothing else of uavfuse, so bad input raises plain ``ValueError``
(the base of ``uavfuse.errors.DatasetError``/``ConfigError``); messages name the argument.
"""

from __future__ import annotations

import numpy as np


def as_boxes(x, name: str) -> np.ndarray:
    """``x`` as float64 ``(N, 4)`` ``[x, y, w, h]``; NaN allowed (callers decide what a NaN row means),
    ±inf and negative width/height not."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1 and a.size == 0:
        a = a.reshape(0, 4)
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"{name}: expected boxes of shape (N, 4) as [x, y, w, h], got shape {a.shape}")
    if np.isinf(a).any():
        raise ValueError(f"{name}: boxes must be finite or NaN, found ±inf")
    negative = (a[:, 2:] < 0).any(axis=1)
    if negative.any():
        raise ValueError(f"{name}: row {int(np.argmax(negative))} has a negative width or height")
    return a


def as_vector(x, name: str, *, allow_nan: bool = False) -> np.ndarray:
    """``x`` as a float64 1-D array; non-finite values raise unless ``allow_nan`` (NaN only)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {a.shape}")
    bad = np.isinf(a) if allow_nan else ~np.isfinite(a)
    if bad.any():
        raise ValueError(
            f"{name}: {int(bad.sum())} non-finite value(s), first at index {int(np.argmax(bad))}"
        )
    return a


def as_bool_vector(x, name: str) -> np.ndarray:
    """``x`` as a 1-D bool array; accepts bool or numeric 0/1 (anything else raises)."""
    a = np.asarray(x)
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {a.shape}")
    if a.dtype == np.bool_:
        return a
    if a.size and not (np.issubdtype(a.dtype, np.number) and np.isin(a, (0, 1)).all()):
        raise ValueError(f"{name}: expected booleans or 0/1 values")
    return a.astype(np.bool_)


def check_lengths(**arrays: np.ndarray) -> int:
    """Common first-axis length of ``arrays``; raises naming all lengths when they differ."""
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"arrays must have the same length, got {lengths}")
    return next(iter(lengths.values()))


def empty_rows(boxes: np.ndarray, name: str) -> np.ndarray:
    """Bool ``(N,)``: rows that are all-NaN (the "no box" encoding); a partly-NaN row raises."""
    nan = np.isnan(boxes)
    empty = nan.all(axis=1)
    partial = nan.any(axis=1) & ~empty
    if partial.any():
        raise ValueError(
            f"{name}: row {int(np.argmax(partial))} is partly NaN; a missing box is an all-NaN row"
        )
    return empty
