"""Anti-UAV accuracy ``Acc`` (α = 0.2, β = 0.3) per sequence, and its plain mean over sequences.

For one sequence of T frames (DESIGN.md §4)::

    acc = Σ_t [IoU_t·δ(v_t) + p_t·(1 − δ(v_t))] / T  −  0.2 · (Σ_t m_t·δ(v_t) / D)^0.3

v_t: ground truth present (``exist``); p_t = 1 iff the prediction is empty; IoU_t on ``[x, y, w, h]``
with no +1 (0 when the prediction is empty). m_t (the miss counted by the penalty) and D by variant:

- ``antiuav`` (default, the Anti-UAV formula): m_t = p_t, D = T* = number of present frames;
  the penalty is 0 when T* = 0.
- ``edtc`` (what EDTC's evaluation code computes): D = T, and on a present frame a non-empty box
  with IoU < 1e-5 is a miss too (m_t = 1). Only the penalty changes: the first sum keeps that frame's
  IoU as computed (≈ 0), as the official Anti-UAV evaluation does — it scores every present frame
  by its IoU and counts tiny-IoU frames only in the miss term. Absent frames are unaffected.
- ``sa`` (state accuracy): no penalty term.

Sequences are summarised with np.bincount (segment sums), so there is no Python loop over frames
or sequences; the list form converts its input and calls the array form.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import NamedTuple

import numpy as np

from ._checks import as_bool_vector, as_boxes, check_lengths, empty_rows
from .boxes import iou_xywh

ACC_VARIANTS = ("antiuav", "edtc", "sa")
ALPHA = 0.2
BETA = 0.3
EDTC_MISS_IOU = 1e-5


def antiuav_acc_arrays(
    pred_xywh, gt_xywh, exist, seq_id, *, variant: str = "antiuav", num_seqs: int | None = None
) -> np.ndarray:
    """Acc per sequence from flat per-frame arrays.

    pred_xywh: float ``(N, 4)`` predicted ``[x, y, w, h]``; an all-NaN row is an empty prediction.
    gt_xywh: float ``(N, 4)``, same pixel frame; read only where ``exist`` (must be finite there),
    anything (NaN, zeros) elsewhere. exist: bool ``(N,)`` (or 0/1). seq_id: int ``(N,)``, ≥ 0, frames
    of a sequence need not be contiguous. Returns float64 ``(num_seqs,)`` indexed by sequence id
    (``num_seqs`` defaults to ``max(seq_id) + 1``); an id with no frames gets NaN.
    """
    if variant not in ACC_VARIANTS:
        raise ValueError(f"variant must be one of {ACC_VARIANTS}, got {variant!r}")
    pred = as_boxes(pred_xywh, "pred_xywh")
    present = as_bool_vector(exist, "exist")
    gt_raw = np.asarray(gt_xywh, dtype=np.float64)
    if gt_raw.shape == (len(present), 4):  # rows of absent frames are never read: blank them first
        gt_raw = np.where(present[:, None], gt_raw, np.nan)
    gt = as_boxes(gt_raw, "gt_xywh")
    seq = np.asarray(seq_id)
    if seq.ndim != 1 or (seq.size and not np.issubdtype(seq.dtype, np.integer)):
        raise ValueError(f"seq_id: expected a 1-D integer array, got dtype {seq.dtype}, shape {seq.shape}")
    n = check_lengths(pred_xywh=pred, gt_xywh=gt, exist=present, seq_id=seq)
    if n and seq.min() < 0:
        raise ValueError("seq_id: sequence ids must be >= 0")
    n_seq = (int(seq.max()) + 1 if n else 0) if num_seqs is None else int(num_seqs)
    if n and seq.max() >= n_seq:
        raise ValueError(f"seq_id: id {int(seq.max())} out of range for num_seqs={n_seq}")

    empty = empty_rows(pred, "pred_xywh")
    bad_gt = present & np.isnan(gt).any(axis=1)
    if bad_gt.any():
        raise ValueError(f"gt_xywh: frame {int(np.argmax(bad_gt))} is present (exist) but its box has NaN")
    scored = present & ~empty
    iou = np.zeros(n)
    iou[scored] = iou_xywh(pred[scored], gt[scored])
    return antiuav_acc_from_iou(iou, empty, present, seq, variant=variant, num_seqs=n_seq)


class AccCounts(NamedTuple):
    """The additive parts of Acc per sequence (float64 ``(num_seqs,)`` each): ``score`` Σ_t of the frame
    scores, ``frames`` T, ``misses`` Σ_t m_t·δ(v_t) and ``denom`` D of the variant (misses and denom 0 for
    ``sa``). Counts of the same sequences over disjoint frames add up (``a + b``), so a stream of frames
    is scored batch by batch in constant memory; :meth:`acc` is the formula of the module docs."""

    score: np.ndarray
    frames: np.ndarray
    misses: np.ndarray
    denom: np.ndarray

    def __add__(self, other: AccCounts) -> AccCounts:  # type: ignore[override]
        return AccCounts(*(a + b for a, b in zip(self, other, strict=True)))

    def acc(self) -> np.ndarray:
        """Acc per sequence (NaN for a sequence without frames)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            acc = self.score / self.frames
        rate = np.divide(self.misses, self.denom, out=np.zeros_like(self.misses), where=self.denom > 0)
        return acc - ALPHA * rate**BETA


def antiuav_acc_counts(
    iou, empty, exist, seq_id, *, variant: str = "antiuav", num_seqs: int | None = None
) -> AccCounts:
    """The :class:`AccCounts` of per-frame IoUs; arguments as in :func:`antiuav_acc_from_iou`."""
    if variant not in ACC_VARIANTS:
        raise ValueError(f"variant must be one of {ACC_VARIANTS}, got {variant!r}")
    present = as_bool_vector(exist, "exist")
    empty = as_bool_vector(empty, "empty")
    iou = np.asarray(iou, dtype=np.float64)
    seq = np.asarray(seq_id)
    n = check_lengths(iou=iou, empty=empty, exist=present, seq_id=seq)
    n_seq = (int(seq.max()) + 1 if n else 0) if num_seqs is None else int(num_seqs)
    scored = present & ~empty
    frame_score = np.where(present, np.where(scored, iou, 0.0), empty.astype(np.float64))

    def per_sequence(weights: np.ndarray) -> np.ndarray:
        return np.bincount(seq, weights=weights.astype(np.float64), minlength=n_seq).astype(np.float64)

    frames = np.bincount(seq, minlength=n_seq).astype(np.float64)
    if variant == "sa":
        return AccCounts(per_sequence(frame_score), frames, np.zeros(n_seq), np.zeros(n_seq))
    miss = present & empty
    if variant == "edtc":
        miss |= scored & (iou < EDTC_MISS_IOU)
    denom = frames if variant == "edtc" else per_sequence(present)
    return AccCounts(per_sequence(frame_score), frames, per_sequence(miss), denom)


def antiuav_acc_from_iou(iou, empty, exist, seq_id, *, variant: str = "antiuav", num_seqs: int | None = None):
    """Acc per sequence from per-frame IoUs, for callers that score boxes against their own GT.

    iou: float ``(N,)``, the IoU of the frame's prediction with its GT (read only where the target is
    present and the prediction non-empty; 0 where a fused box came from a modality that marks the
    target absent). empty: bool ``(N,)``, the prediction is empty. exist, seq_id, variant and num_seqs
    as in :func:`antiuav_acc_arrays`. Returns float64 ``(num_seqs,)``.
    """
    return antiuav_acc_counts(iou, empty, exist, seq_id, variant=variant, num_seqs=num_seqs).acc()


def _frames_to_arrays(pred: Sequence, gt: Sequence, exist: Sequence, where: str):
    """Per-frame lists → ``(pred (T, 4), gt (T, 4), exist (T,))`` with NaN rows for "no box"."""
    present = as_bool_vector(np.asarray(exist).reshape(-1), f"{where}: exist")
    n = len(present)
    if len(pred) != n or len(gt) != n:
        raise ValueError(f"{where}: pred, gt and exist lengths differ ({len(pred)}, {len(gt)}, {n})")
    if n == 0:
        raise ValueError(f"{where}: a sequence needs at least one frame")
    pred_len = np.array([len(p) for p in pred], dtype=np.int64)
    is_box = pred_len == 4
    bad = ~is_box & (pred_len != 0)
    bad[bad] = [not (len(pred[t]) == 1 and pred[t][0] == 0) for t in np.flatnonzero(bad)]
    if bad.any():
        t = int(np.argmax(bad))
        raise ValueError(f"{where}: prediction of frame {t} must be [x, y, w, h], [] or [0], got {pred[t]!r}")
    pred_arr = np.full((n, 4), np.nan)
    if is_box.any():
        pred_arr[is_box] = [pred[t] for t in np.flatnonzero(is_box)]
    present_idx = np.flatnonzero(present)
    gt_present = [gt[t] for t in present_idx]
    bad_gt = [t for t, g in zip(present_idx, gt_present, strict=True) if len(g) != 4]
    if bad_gt:
        raise ValueError(
            f"{where}: frame {bad_gt[0]} is present but its gt is {gt[bad_gt[0]]!r}, not [x, y, w, h]"
        )
    gt_arr = np.full((n, 4), np.nan)
    if gt_present:
        gt_arr[present_idx] = gt_present
    return pred_arr, gt_arr, present


def antiuav_acc(pred: Sequence, gt: Sequence, exist: Sequence, *, variant: str = "antiuav") -> float:
    """Acc of one sequence from per-frame lists.

    pred: per frame ``[x, y, w, h]``, or ``[]`` / ``[0]`` for an empty prediction. gt: per frame
    ``[x, y, w, h]``; absent frames may hold anything (``[]``, ``[0]``, ``[0, 0, 0, 0]``) since absence
    is decided by ``exist`` (0/1 per frame). At least one frame.
    """
    p, g, e = _frames_to_arrays(pred, gt, exist, "sequence")
    return float(antiuav_acc_arrays(p, g, e, np.zeros(len(e), dtype=np.int64), variant=variant)[0])


def antiuav_acc_dataset(
    sequences: Iterable[tuple[Sequence, Sequence, Sequence]]
    | Mapping[str, tuple[Sequence, Sequence, Sequence]],
    *,
    variant: str = "antiuav",
) -> float:
    """Plain (unweighted) mean over sequences of `antiuav_acc`; each item is ``(pred, gt, exist)``.

    A mapping is read as ``{sequence name: (pred, gt, exist)}`` (names appear in error messages).
    No sequences → NaN.
    """
    items = list(sequences.items()) if isinstance(sequences, Mapping) else list(enumerate(sequences))
    if not items:
        return float("nan")
    parts = [_frames_to_arrays(*seq, f"sequence {name!r}") for name, seq in items]
    seq_id = np.repeat(np.arange(len(parts)), [len(p[2]) for p in parts])
    acc = antiuav_acc_arrays(
        np.concatenate([p[0] for p in parts]),
        np.concatenate([p[1] for p in parts]),
        np.concatenate([p[2] for p in parts]),
        seq_id,
        variant=variant,
        num_seqs=len(parts),
    )
    return float(acc.mean())
