"""Box conversions, YOLOv5 decoding, pairwise IoU and CIoU against hand-computed values."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.detector.boxes import (
    box_iou,
    ciou,
    decode_level,
    decode_wh,
    decode_xy,
    xywh_to_xyxy,
    xyxy_to_xywh,
)

finite = st.floats(-1e3, 1e3, allow_nan=False, width=64)
positive = st.floats(0.0, 1e3, allow_nan=False, width=64)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(finite, finite, positive, positive), min_size=1, max_size=8))
def test_xywh_xyxy_round_trip(rows):
    boxes = torch.tensor(rows, dtype=torch.float64)
    xyxy = xywh_to_xyxy(boxes)
    assert torch.allclose(xyxy[:, 2] - xyxy[:, 0], boxes[:, 2])
    assert torch.allclose((xyxy[:, 1] + xyxy[:, 3]) / 2, boxes[:, 1])
    assert torch.allclose(xyxy_to_xywh(xyxy), boxes, atol=1e-9)


def test_decode_xy_wh_hand_values():
    t = torch.tensor([0.0, 100.0, -100.0])
    assert torch.allclose(decode_xy(t), torch.tensor([0.5, 1.5, -0.5]))
    anchor = torch.tensor(10.0)
    assert torch.allclose(decode_wh(t, anchor), torch.tensor([10.0, 40.0, 0.0]))
    # σ(t) = 0.25 → (2·0.25)² = 0.25 of the anchor
    assert torch.allclose(decode_wh(torch.tensor(math.log(1 / 3)), anchor), torch.tensor(2.5))


def test_decode_level_cells_strides_and_anchors():
    anchors = torch.tensor([[10.0, 13.0], [16.0, 30.0]])
    raw = torch.zeros(1, 2, 3, 4, 4)  # B=1, A=2, H=3, W=4
    raw[0, 1, 2, 3] = torch.tensor([100.0, -100.0, 100.0, 0.0])
    out = decode_level(raw, 8.0, anchors)
    assert out.shape == (1, 2, 3, 4, 4)
    # zero logits: centre of the cell, anchor size
    assert torch.allclose(out[0, 0, 1, 2], torch.tensor([(0.5 + 2) * 8, (0.5 + 1) * 8, 10.0, 13.0]))
    # saturated logits at row 2, column 3: x = (1.5 + 3)·8, y = (−0.5 + 2)·8, w = 4·16, h = 30
    assert torch.allclose(out[0, 1, 2, 3], torch.tensor([36.0, 12.0, 64.0, 30.0]))


def test_box_iou_hand_values_and_degenerate():
    a = torch.tensor([[0.0, 0.0, 2.0, 2.0], [0.0, 0.0, 0.0, 0.0]])
    b = torch.tensor([[0.0, 0.0, 2.0, 2.0], [1.0, 0.0, 3.0, 2.0], [5.0, 5.0, 6.0, 6.0], [0.0, 0.0, 0.0, 0.0]])
    iou = box_iou(a, b)
    expected = torch.tensor([[1.0, 2 / 6, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    assert torch.allclose(iou, expected)
    assert torch.isfinite(iou).all()
    # batched leading dims and symmetry
    batch = torch.rand(3, 5, 2) * 10
    boxes = torch.cat((batch, batch + torch.rand(3, 5, 2) * 5), -1)
    pairwise = box_iou(boxes, boxes)
    assert pairwise.shape == (3, 5, 5)
    assert torch.allclose(pairwise, pairwise.transpose(1, 2))
    assert torch.allclose(torch.diagonal(pairwise, dim1=1, dim2=2), torch.ones(3, 5))


def _ciou_terms(b1, b2):
    """Independent float64 (IoU, ρ²/c², v) from the definition (no eps)."""
    (x1, y1, w1, h1), (x2, y2, w2, h2) = b1, b2
    ix = max(0.0, min(x1 + w1 / 2, x2 + w2 / 2) - max(x1 - w1 / 2, x2 - w2 / 2))
    iy = max(0.0, min(y1 + h1 / 2, y2 + h2 / 2) - max(y1 - h1 / 2, y2 - h2 / 2))
    inter = ix * iy
    iou = inter / (w1 * h1 + w2 * h2 - inter)
    cw = max(x1 + w1 / 2, x2 + w2 / 2) - min(x1 - w1 / 2, x2 - w2 / 2)
    ch = max(y1 + h1 / 2, y2 + h2 / 2) - min(y1 - h1 / 2, y2 - h2 / 2)
    distance = ((x1 - x2) ** 2 + (y1 - y2) ** 2) / (cw**2 + ch**2)
    v = 4 / math.pi**2 * (math.atan(w2 / h2) - math.atan(w1 / h1)) ** 2
    return iou, distance, v


def _ciou_reference(b1, b2):
    iou, distance, v = _ciou_terms(b1, b2)
    alpha = v / (1 - iou + v) if v else 0.0
    return iou - distance - alpha * v


@pytest.mark.parametrize(
    ("b1", "b2", "expected"),
    [
        ((3.0, 4.0, 2.0, 5.0), (3.0, 4.0, 2.0, 5.0), 1.0),  # identical
        ((1.0, 1.0, 2.0, 2.0), (5.0, 1.0, 2.0, 2.0), -16 / 40),  # disjoint: ρ² = 16, c² = 6² + 2²
        ((2.0, 2.0, 4.0, 4.0), (2.0, 2.0, 2.0, 2.0), 0.25),  # nested, same centre and aspect
        ((2.0, 2.0, 4.0, 4.0), (1.5, 2.0, 2.0, 2.0), 0.25 - 0.25 / 32),  # nested, shifted: c² = 4² + 4²
    ],
)
def test_ciou_hand_values(b1, b2, expected):
    got = ciou(torch.tensor(b1, dtype=torch.float64), torch.tensor(b2, dtype=torch.float64))
    assert float(got) == pytest.approx(expected, abs=1e-6)
    assert float(got) == pytest.approx(_ciou_reference(b1, b2), abs=1e-6)


def test_ciou_aspect_term():
    b1, b2 = (0.0, 0.0, 4.0, 2.0), (0.0, 0.0, 2.0, 4.0)
    iou = 4 / 12
    v = 4 / math.pi**2 * (math.atan(0.5) - math.atan(2.0)) ** 2
    expected = iou - v * v / (v - iou + 1)
    got = ciou(torch.tensor(b1, dtype=torch.float64), torch.tensor(b2, dtype=torch.float64))
    assert float(got) == pytest.approx(expected, abs=1e-6)


def test_ciou_alpha_carries_no_gradient():
    """The gradient is that of IoU − ρ²/c² − α·v with α frozen at its value (the reference)."""
    start, other = [0.3, 0.2, 4.0, 2.0], (0.0, 0.0, 2.0, 3.0)
    box = torch.tensor(start, dtype=torch.float64, requires_grad=True)
    ciou(box, torch.tensor(other, dtype=torch.float64), eps=0.0).backward()
    iou0, _, v0 = _ciou_terms(start, other)
    alpha = v0 / (v0 - iou0 + 1)

    def frozen(b):
        iou, distance, v = _ciou_terms(b, other)
        return iou - distance - alpha * v

    step = 1e-6
    numeric = []
    for i in range(4):
        hi, lo = list(start), list(start)
        hi[i] += step
        lo[i] -= step
        numeric.append((frozen(hi) - frozen(lo)) / (2 * step))
    assert torch.allclose(box.grad, torch.tensor(numeric, dtype=torch.float64), atol=1e-7)
    assert box.grad[2] != 0  # the aspect term does act through v


def test_ciou_finite_on_zero_size_and_extreme_boxes():
    b1 = torch.tensor(
        [[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 5.0], [0.0, 0.0, 1e6, 1e-6], [5.0, 5.0, 2.0, 2.0]]
    )
    b2 = torch.tensor(
        [[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 3.0, 0.0], [1e5, 1e5, 1e-6, 1e6], [5.0, 5.0, 0.0, 0.0]]
    )
    b1.requires_grad_(True)
    out = ciou(b1, b2)
    assert torch.isfinite(out).all()
    assert (out <= 1).all() and (out > -1.5).all()
    out.sum().backward()
    assert torch.isfinite(b1.grad).all()


@pytest.mark.parametrize("scale", [0.5625, 1.0, 37.0, 1e3])  # areas ≫ eps = 1e-7
def test_ciou_exact_and_near_exact_matches_are_finite(scale):
    box = torch.tensor([0.5625, 0.8125, 0.875, 0.5625]) * scale
    up = torch.nextafter(box, torch.full_like(box, math.inf))
    for other in (box, up, torch.stack((box[0], box[1], up[2], up[3]))):
        value = ciou(box, other)
        assert torch.isfinite(value) and float(value) == pytest.approx(1.0, abs=1e-5)
