"""Anti-UAV Acc: hand values per variant, limits, edge cases, array form vs a per-frame reference."""

import functools
import itertools
import math
import operator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.metrics import (
    AccCounts,
    antiuav_acc,
    antiuav_acc_arrays,
    antiuav_acc_counts,
    antiuav_acc_dataset,
    antiuav_acc_from_iou,
)

GT = [10, 10, 10, 10]
# frames: IoU 1 | IoU 1/3 | empty on present (miss) | empty on absent (1) | box on absent (0)
PRED = [[0, 0, 10, 10], [5, 0, 10, 10], [], [], [1, 1, 2, 2]]
GTS = [[0, 0, 10, 10], [0, 0, 10, 10], GT, [0], [0, 0, 0, 0]]
EXIST = [1, 1, 1, 0, 0]


def test_hand_values_all_variants():
    first = (1 + 1 / 3 + 0 + 1 + 0) / 5  # 7/15
    assert antiuav_acc(PRED, GTS, EXIST) == pytest.approx(first - 0.2 * (1 / 3) ** 0.3, abs=1e-14)
    assert antiuav_acc(PRED, GTS, EXIST) == pytest.approx(0.3228220480016938, abs=1e-12)
    assert antiuav_acc(PRED, GTS, EXIST, variant="edtc") == pytest.approx(
        first - 0.2 * (1 / 5) ** 0.3, abs=1e-14
    )
    assert antiuav_acc(PRED, GTS, EXIST, variant="edtc") == pytest.approx(0.3432598941226647, abs=1e-12)
    assert antiuav_acc(PRED, GTS, EXIST, variant="sa") == pytest.approx(7 / 15, abs=1e-15)


def test_edtc_counts_zero_iou_boxes_as_misses_in_penalty_only():
    pred = [[10, 0, 10, 10], [0, 0, 10, 10]]  # touching box (IoU 0) then a perfect one
    gt = [[0, 0, 10, 10], [0, 0, 10, 10]]
    assert antiuav_acc(pred, gt, [1, 1]) == pytest.approx(0.5, abs=1e-15)  # no empty prediction
    assert antiuav_acc(pred, gt, [1, 1], variant="edtc") == pytest.approx(0.5 - 0.2 * 0.5**0.3, abs=1e-15)
    assert antiuav_acc(pred, gt, [1, 1], variant="edtc") == pytest.approx(0.33754952, abs=1e-8)


def test_edtc_first_sum_keeps_tiny_iou():
    # IoU = 1e-4 / (2e4 - 1e-4) ≈ 5e-9 < 1e-5: a miss for the penalty, but still added to the first sum
    pred = [[99.99, 99.99, 100, 100], [0, 0, 100, 100]]
    gt = [[0, 0, 100, 100], [0, 0, 100, 100]]
    tiny = 1e-4 / (2e4 - 1e-4)
    got = antiuav_acc(pred, gt, [1, 1], variant="edtc")
    assert got == pytest.approx((tiny + 1) / 2 - 0.2 * 0.5**0.3, abs=1e-13)
    assert got != pytest.approx(0.5 - 0.2 * 0.5**0.3, abs=1e-12)
    # an IoU just above 1e-5 is not a miss
    assert antiuav_acc([[0, 0, 1, 1]], [[0, 0, 1, 1e4]], [1], variant="edtc") == pytest.approx(1e-4, rel=1e-9)


def test_limits():
    boxes = [[i, i, 5, 5] for i in range(4)]
    assert antiuav_acc(boxes, boxes, [1] * 4) == pytest.approx(1.0, abs=1e-15)  # perfect
    for v in ("antiuav", "edtc"):
        assert antiuav_acc([[]] * 4, boxes, [1] * 4, variant=v) == pytest.approx(-0.2, abs=1e-15)
    assert antiuav_acc([[]] * 4, boxes, [1] * 4, variant="sa") == 0.0
    # all-absent sequence: T* = 0, penalty 0 (no division by zero)
    assert antiuav_acc([[0]] * 3, [[0]] * 3, [0] * 3) == 1.0
    assert antiuav_acc([[1, 1, 1, 1]] * 3, [[]] * 3, [0] * 3) == 0.0
    assert antiuav_acc([[1, 1, 1, 1]] * 3, [[]] * 3, [0] * 3, variant="edtc") == 0.0
    # single frame
    assert antiuav_acc([[0, 0, 2, 2]], [[1, 0, 2, 2]], [1]) == pytest.approx(1 / 3, abs=1e-15)
    assert antiuav_acc([[]], [[1, 0, 2, 2]], [True]) == pytest.approx(-0.2, abs=1e-15)


def test_bad_input():
    with pytest.raises(ValueError, match="variant"):
        antiuav_acc([[]], [[0]], [0], variant="x")
    with pytest.raises(ValueError, match="frame 0 is present"):
        antiuav_acc([[]], [[0]], [1])
    with pytest.raises(ValueError, match="at least one frame"):
        antiuav_acc([], [], [])
    with pytest.raises(ValueError, match="prediction of frame 1"):
        antiuav_acc([[], [1, 2]], [[0], [0]], [0, 0])
    with pytest.raises(ValueError, match="lengths differ"):
        antiuav_acc([[]], [[0], [0]], [0, 0])
    with pytest.raises(ValueError, match="'seqB'"):
        antiuav_acc_dataset({"seqA": ([[]], [[0]], [0]), "seqB": ([[]], [[0]], [1])})


def _reference_acc(pred, gt, exist, variant):
    """Per-frame loop straight from the formula (independent of the array implementation)."""
    t_all = len(exist)
    score, miss, present = 0.0, 0, 0
    for p, g, e in zip(pred, gt, exist, strict=True):
        empty = len(p) == 0
        if not e:
            score += 1.0 if empty else 0.0
            continue
        present += 1
        iou = 0.0
        if not empty:
            ix = max(0.0, min(p[0] + p[2], g[0] + g[2]) - max(p[0], g[0]))
            iy = max(0.0, min(p[1] + p[3], g[1] + g[3]) - max(p[1], g[1]))
            union = p[2] * p[3] + g[2] * g[3] - ix * iy
            iou = ix * iy / union if union > 0 else 0.0
        score += iou
        miss += empty or (variant == "edtc" and iou < 1e-5)
    acc = score / t_all
    if variant == "antiuav" and present:
        acc -= 0.2 * (miss / present) ** 0.3
    if variant == "edtc":
        acc -= 0.2 * (miss / t_all) ** 0.3
    return acc


def _random_sequences(rng, n_seq):
    seqs = []
    for _ in range(n_seq):
        t = int(rng.integers(1, 30))
        exist = rng.random(t) < rng.uniform(0, 1)
        gt = [[*rng.uniform(0, 40, 2), *rng.uniform(1, 20, 2)] if e else [0] for e in exist]
        pred = []
        for g, e in zip(gt, exist, strict=True):
            r = rng.random()
            if r < 0.25:
                pred.append([])
            elif e and r < 0.7:
                pred.append([g[0] + rng.normal(0, 3), g[1] + rng.normal(0, 3), g[2], g[3]])
            else:
                pred.append([*rng.uniform(0, 40, 2), *rng.uniform(1, 20, 2)])
        seqs.append((pred, gt, exist.astype(int).tolist()))
    return seqs


@pytest.mark.parametrize("variant", ["antiuav", "edtc", "sa"])
def test_array_form_matches_reference_loop(variant):
    rng = np.random.default_rng(1)
    seqs = _random_sequences(rng, 40)
    ref = [_reference_acc(*s, variant) for s in seqs]
    per_seq = [antiuav_acc(*s, variant=variant) for s in seqs]
    np.testing.assert_allclose(per_seq, ref, rtol=0, atol=1e-12)
    assert antiuav_acc_dataset(seqs, variant=variant) == pytest.approx(np.mean(ref), abs=1e-12)

    # flat arrays with interleaved (shuffled) frames and an unused id give the same per-sequence values
    rows = [(p, g, e, i) for i, s in enumerate(seqs) for p, g, e in zip(*s, strict=True)]
    rows = [rows[j] for j in rng.permutation(len(rows))]
    pred = np.array([p if len(p) == 4 else [np.nan] * 4 for p, _, _, _ in rows])
    gt = np.array([g if len(g) == 4 else [np.nan] * 4 for _, g, _, _ in rows])
    exist = np.array([e for _, _, e, _ in rows], dtype=bool)
    seq_id = np.array([i for _, _, _, i in rows])
    out = antiuav_acc_arrays(pred, gt, exist, seq_id, variant=variant, num_seqs=len(seqs) + 1)
    np.testing.assert_allclose(out[:-1], ref, rtol=0, atol=1e-12)
    assert math.isnan(out[-1])


def test_dataset_is_plain_mean_and_empty_dataset_is_nan():
    short = ([[0, 0, 1, 1]], [[0, 0, 1, 1]], [1])  # acc 1, 1 frame
    long_ = ([[]] * 9, [[0]] * 9, [0] * 9)  # acc 1 over 9 absent frames
    bad = ([[]] * 2, [[0, 0, 1, 1]] * 2, [1, 1])  # acc -0.2
    assert antiuav_acc_dataset([short, long_, bad]) == pytest.approx((1 + 1 - 0.2) / 3, abs=1e-15)
    assert math.isnan(antiuav_acc_dataset([]))


def test_array_input_validation():
    ok = dict(pred_xywh=np.zeros((2, 4)), gt_xywh=np.ones((2, 4)), exist=[1, 1], seq_id=[0, 0])
    assert antiuav_acc_arrays(**ok).shape == (1,)
    with pytest.raises(ValueError, match="partly NaN"):
        antiuav_acc_arrays(**{**ok, "pred_xywh": [[np.nan, 0, 1, 1], [0, 0, 1, 1]]})
    with pytest.raises(ValueError, match="integer"):
        antiuav_acc_arrays(**{**ok, "seq_id": [0.0, 1.0]})
    with pytest.raises(ValueError, match="out of range"):
        antiuav_acc_arrays(**ok, num_seqs=0)
    with pytest.raises(ValueError, match="same length"):
        antiuav_acc_arrays(**{**ok, "exist": [1]})
    assert antiuav_acc_arrays(np.zeros((0, 4)), np.zeros((0, 4)), [], np.zeros(0, int)).shape == (0,)


def test_absent_gt_rows_are_never_read():
    gt = np.array([[0, 0, 4, 4], [-1, -1, -1, -1], [np.inf, 0, 0, 0]])
    out = antiuav_acc_arrays(np.full((3, 4), np.nan), gt, [1, 0, 0], [0, 0, 0])
    assert out[0] == pytest.approx(2 / 3 - 0.2, abs=1e-15)
    with pytest.raises(ValueError, match="gt_xywh: row 0 has a negative width"):
        antiuav_acc_arrays(np.full((1, 4), np.nan), [[0, 0, -4, 4]], [1], [0])


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40),
    cuts=st.lists(st.integers(0, 40), max_size=4),
    variant=st.sampled_from(["antiuav", "edtc", "sa"]),
    seed=st.integers(0, 2**16),
)
def test_counts_of_consecutive_batches_add_up_to_the_whole_streams_acc(n, cuts, variant, seed):
    """Streaming Acc (``uavfuse detect``): summed per-batch counts give exactly the Acc of all frames."""
    rng = np.random.default_rng(seed)
    iou = rng.choice([0.0, 1e-6, 0.3, 1.0], n)
    empty, exist = rng.random(n) < 0.3, rng.random(n) < 0.7
    seq = rng.integers(0, 2, n)
    whole = antiuav_acc_from_iou(iou, empty, exist, seq, variant=variant, num_seqs=2)
    bounds = [0, *sorted(c for c in cuts if c < n), n]
    parts = [
        antiuav_acc_counts(iou[a:b], empty[a:b], exist[a:b], seq[a:b], variant=variant, num_seqs=2)
        for a, b in itertools.pairwise(bounds)
    ]
    np.testing.assert_allclose(functools.reduce(operator.add, parts).acc(), whole, rtol=0, atol=1e-12)
    assert isinstance(parts[0] + parts[-1], AccCounts)
