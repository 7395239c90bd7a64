"""YOLOv5 target assignment on hand-made cases and against a per-target Python reference."""

import math
import random

import pytest
import torch

from uavfuse.detector.assign import build_targets, validate_targets
from uavfuse.errors import DatasetError

STRIDES = torch.tensor([8.0, 16.0])
# grid units at stride 8: 1×1, 5×5, 2×2; at stride 16: 1×1, 2×2, 4×4
ANCHORS_PX = torch.tensor(
    [[[8.0, 8.0], [40.0, 40.0], [16.0, 16.0]], [[16.0, 16.0], [32.0, 32.0], [64.0, 64.0]]]
)
GRIDS = [(8, 8), (4, 4)]  # a 64×64 input


def _rows(assignment):
    """Set of (image, anchor, gj, gi, box…, cls) tuples of one level."""
    return {
        (int(b), int(a), int(j), int(i), *(round(float(v), 5) for v in box), int(c))
        for b, a, j, i, box, c in zip(
            assignment.image,
            assignment.anchor,
            assignment.gj,
            assignment.gi,
            assignment.box,
            assignment.cls,
            strict=True,
        )
    }


def test_known_cell_anchor_and_neighbours():
    # centre (18, 30) px = (2.25, 3.75) cells at stride 8, size 8 px = 1 cell
    targets = torch.tensor([[1.0, 0.0, 18.0, 30.0, 8.0, 8.0]])
    level0, level1 = build_targets(targets, GRIDS, STRIDES, ANCHORS_PX)
    # anchors 0 (1×1, ratio 1) and 2 (2×2, ratio 2) pass; anchor 1 (5×5, ratio 5) fails.
    # x frac 0.25 < 0.5 and gx > 1 → left cell (gi 1); y: (8 − 3.75) mod 1 = 0.25 → lower cell (gj 4).
    expected = set()
    for anchor in (0, 2):
        expected |= {
            (1, anchor, 3, 2, 0.25, 0.75, 1.0, 1.0, 0),  # own cell
            (1, anchor, 3, 1, 1.25, 0.75, 1.0, 1.0, 0),  # left neighbour
            (1, anchor, 4, 2, 0.25, -0.25, 1.0, 1.0, 0),  # lower neighbour
        }
    assert _rows(level0) == expected
    assert len(level0.image) == 6
    assert torch.allclose(level0.anchor_wh[level0.anchor == 2], torch.tensor([2.0, 2.0]))
    # stride 16: (1.125, 1.875) cells, size 0.5 → anchor 0 (ratio 2) only; x frac .125 and gx > 1 → left;
    # y: (4 − 1.875) mod 1 = 0.125, 2.125 > 1 → lower neighbour.
    assert _rows(level1) == {
        (1, 0, 1, 1, 0.125, 0.875, 0.5, 0.5, 0),
        (1, 0, 1, 0, 1.125, 0.875, 0.5, 0.5, 0),
        (1, 0, 2, 1, 0.125, -0.125, 0.5, 0.5, 0),
    }


def test_right_and_upper_neighbours_and_half_cell_rule():
    # (3.75, 2.25) cells: right (gi 4) and upper (gj 1) neighbours
    (level0, _) = build_targets(torch.tensor([[0.0, 0.0, 30.0, 18.0, 8.0, 8.0]]), GRIDS, STRIDES, ANCHORS_PX)
    cells = {
        (int(j), int(i))
        for j, i in zip(level0.gj[level0.anchor == 0], level0.gi[level0.anchor == 0], strict=True)
    }
    assert cells == {(2, 3), (2, 4), (1, 3)}
    # exactly at a cell centre (frac 0.5): neither side qualifies (strict < g) → own cell only
    (level0, _) = build_targets(torch.tensor([[0.0, 0.0, 20.0, 28.0, 8.0, 8.0]]), GRIDS, STRIDES, ANCHORS_PX)
    assert {(int(j), int(i)) for j, i in zip(level0.gj, level0.gi, strict=True)} == {(3, 2)}


def test_no_neighbour_outside_the_grid_and_clamping():
    # (0.25, 7.75) cells: left needs gx > 1 (fails), lower needs (8 − 7.75) > 1 (fails) → no neighbours
    (level0, _) = build_targets(torch.tensor([[0.0, 0.0, 2.0, 62.0, 8.0, 8.0]]), GRIDS, STRIDES, ANCHORS_PX)
    assert {(int(j), int(i)) for j, i in zip(level0.gj, level0.gi, strict=True)} == {(7, 0)}
    # centre exactly on the right border: cell 8 is clamped to 7, offset becomes 1.0 (as the reference)
    (level0, _) = build_targets(torch.tensor([[0.0, 0.0, 64.0, 20.0, 8.0, 8.0]]), GRIDS, STRIDES, ANCHORS_PX)
    own = (level0.anchor == 0) & (level0.gj == 2)
    assert set(level0.gi[own].tolist()) == {7}
    assert torch.allclose(level0.box[own][:, 0], torch.ones(int(own.sum())))


@pytest.mark.parametrize(("size", "matched"), [(32.0, False), (31.9, True), (2.0, False), (2.01, True)])
def test_anchor_ratio_rule(size, matched):
    # one level, one anchor of 8 px: ratio max(r, 1/r) must be < 4 on both axes (strict)
    targets = torch.tensor([[0.0, 0.0, 20.0, 20.0, size, 8.0]])
    (level,) = build_targets(targets, [(8, 8)], STRIDES[:1], torch.tensor([[[8.0, 8.0]]]))
    assert (level.image.numel() > 0) == matched


def test_zero_size_and_empty_targets_assign_nothing():
    targets = torch.tensor([[0.0, 0.0, 20.0, 20.0, 0.0, 8.0], [0.0, 0.0, 20.0, 20.0, 0.0, 0.0]])
    for level in build_targets(targets, GRIDS, STRIDES, ANCHORS_PX):
        assert level.image.numel() == 0
    for level in build_targets(torch.zeros(0, 6), GRIDS, STRIDES, ANCHORS_PX):
        assert level.image.numel() == 0 and level.box.shape == (0, 4)


def _reference_assign(targets, grid, stride, anchors_px, anchor_t=4.0, g=0.5):
    """Per-target, per-anchor, per-offset loops following ComputeLoss.build_targets."""
    height, width = grid
    rows = {}
    for t, (b, c, cx, cy, w, h) in enumerate(targets.tolist()):
        gx, gy, gw, gh = cx / stride, cy / stride, w / stride, h / stride
        for a, (aw, ah) in enumerate((anchors_px / stride).tolist()):
            rw, rh = gw / aw, gh / ah
            if max(rw, 1 / rw if rw else math.inf, rh, 1 / rh if rh else math.inf) >= anchor_t:
                continue
            offsets = [(0.0, 0.0)]
            if gx % 1 < g and gx > 1:
                offsets.append((g, 0.0))
            if gy % 1 < g and gy > 1:
                offsets.append((0.0, g))
            if (width - gx) % 1 < g and width - gx > 1:
                offsets.append((-g, 0.0))
            if (height - gy) % 1 < g and height - gy > 1:
                offsets.append((0.0, -g))
            for ox, oy in offsets:
                gi = min(max(int(gx - ox), 0), width - 1)
                gj = min(max(int(gy - oy), 0), height - 1)
                rows[(int(b), a, gj, gi, int(c), t)] = (gx - gi, gy - gj, gw, gh)
    return rows


def test_matches_python_reference_on_random_targets():
    rng = random.Random(0)
    rows = []
    for _ in range(60):
        rows.append(
            [
                rng.randrange(3),
                rng.randrange(2),
                rng.uniform(0, 64),
                rng.uniform(0, 64),
                rng.uniform(1, 70),
                rng.uniform(1, 70),
            ]
        )
    targets = torch.tensor(rows)
    for level, (grid, stride, anchors) in enumerate(zip(GRIDS, STRIDES.tolist(), ANCHORS_PX, strict=True)):
        got = build_targets(targets, GRIDS, STRIDES, ANCHORS_PX)[level]
        expected = _reference_assign(targets, grid, stride, anchors)
        got_rows = {
            (int(b), int(a), int(j), int(i), int(c), int(t)): tuple(box.tolist())
            for b, a, j, i, box, c, t in zip(
                got.image, got.anchor, got.gj, got.gi, got.box, got.cls, got.target, strict=True
            )
        }
        assert len(got_rows) == got.image.numel()  # no duplicate (target, anchor, cell)
        assert got_rows.keys() == expected.keys()
        for key, box in got_rows.items():
            assert box == pytest.approx(expected[key], abs=1e-4)
        assert len(got_rows) > 60  # the random set exercises many matches and neighbours


def test_reference_row_order_offset_group_then_anchor_then_target():
    # t0 at (2.25, 3.75) cells, 1×1: anchors 0, 2; neighbours left, lower.
    # t1 at (5.25, 1.25) cells, 1.5×1.5: anchors 0, 1, 2; neighbours left, upper.
    targets = torch.tensor([[0.0, 0.0, 18.0, 30.0, 8.0, 8.0], [0.0, 0.0, 42.0, 10.0, 12.0, 12.0]])
    level0 = build_targets(targets, GRIDS, STRIDES, ANCHORS_PX)[0]
    own = [(0, 0), (0, 1), (1, 1), (2, 0), (2, 1)]
    expected = (
        own + own + [(0, 1), (1, 1), (2, 1)] + [(0, 0), (2, 0)]
    )  # own, left, upper, (right: none), lower
    assert list(zip(level0.anchor.tolist(), level0.target.tolist(), strict=True)) == expected


def test_validate_targets_messages():
    validate_targets(torch.tensor([[1.0, 0.0, 5.0, 5.0, 0.0, 2.0]]), batch_size=2, num_classes=1)
    with pytest.raises(DatasetError, match="shape"):
        validate_targets(torch.zeros(3, 5), batch_size=1, num_classes=1)
    with pytest.raises(DatasetError, match="image indices"):
        validate_targets(torch.tensor([[2.0, 0.0, 5.0, 5.0, 1.0, 1.0]]), batch_size=2, num_classes=1)
    with pytest.raises(DatasetError, match="classes"):
        validate_targets(torch.tensor([[0.0, 1.0, 5.0, 5.0, 1.0, 1.0]]), batch_size=1, num_classes=1)
    with pytest.raises(DatasetError, match="widths"):
        validate_targets(torch.tensor([[0.0, 0.0, 5.0, 5.0, -1.0, 1.0]]), batch_size=1, num_classes=1)
    with pytest.raises(DatasetError, match="NaN"):
        validate_targets(torch.tensor([[0.0, 0.0, math.nan, 5.0, 1.0, 1.0]]), batch_size=1, num_classes=1)
