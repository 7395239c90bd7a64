"""Batched greedy NMS vs a brute-force reference; post-processing and frame-level selection."""

import math
from types import SimpleNamespace

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.detector.model import DetectorOutput
from uavfuse.detector.postprocess import (
    flatten_predictions,
    nms,
    postprocess,
    select_detection,
    sigma2_from_variances,
)


def _iou(a, b):
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _brute_force_nms(boxes, scores, valid, thres, max_det=None):
    """Textbook greedy NMS on Python lists for one image → set of kept indices."""
    order = sorted((i for i in range(len(scores)) if valid[i]), key=lambda i: -scores[i])
    kept = []
    for i in order:
        if all(_iou(boxes[i], boxes[j]) <= thres for j in kept):
            kept.append(i)
    return set(kept[:max_det] if max_det is not None else kept)


def _random_boxes(gen, batch, num, spread=30.0):
    xy = torch.rand(batch, num, 2, generator=gen) * spread
    wh = torch.rand(batch, num, 2, generator=gen) * 12 + 0.5
    return torch.cat((xy, xy + wh), -1)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    num=st.integers(0, 40),
    thres=st.sampled_from([0.1, 0.3, 0.45, 0.7]),
    block=st.sampled_from([1, 3, 7, 256]),
    max_det=st.sampled_from([None, 1, 5]),
)
def test_nms_matches_brute_force(seed, num, thres, block, max_det):
    gen = torch.Generator().manual_seed(seed)
    batch = 3
    boxes = _random_boxes(gen, batch, num)
    scores = torch.rand(batch, num, generator=gen)
    valid = torch.rand(batch, num, generator=gen) > 0.2
    keep = nms(boxes, scores, thres, valid=valid, max_det=max_det, block=block)
    assert keep.shape == (batch, num) and keep.dtype == torch.bool
    for b in range(batch):
        expected = _brute_force_nms(boxes[b].tolist(), scores[b].tolist(), valid[b].tolist(), thres, max_det)
        assert set(keep[b].nonzero().flatten().tolist()) == expected


def test_nms_suppression_chain_across_blocks():
    # boxes 0 > 1 > 2 > 3 > 4 in score, each overlapping only its neighbours: greedy keeps 0, 2, 4
    boxes = torch.tensor([[[float(i), 0.0, i + 1.6, 1.0] for i in range(5)]])  # neighbour IoU 0.6 / 2.6
    scores = torch.tensor([[0.9, 0.8, 0.7, 0.6, 0.5]])
    for block in (1, 2, 5):
        assert nms(boxes, scores, 0.2, block=block)[0].tolist() == [True, False, True, False, True]
    # non-finite scores are never kept
    scores[0, 0] = math.nan
    assert not nms(boxes, scores, 0.2)[0, 0]


def _stand_in(strides=(8.0, 16.0)):
    anchors = torch.tensor([[[8.0, 8.0], [16.0, 12.0]], [[32.0, 32.0], [48.0, 24.0]]])
    return SimpleNamespace(strides=torch.tensor(strides), anchors_px=anchors, num_classes=1)


def _outputs(batch=2, gaussian=True, evidential=True, obj=-12.0):
    """A 64×64 input: level grids 8×8 and 4×4, 2 anchors, nc = 1, all objectness logits at ``obj``."""
    raw = [torch.zeros(batch, 2, 8, 8, 6), torch.zeros(batch, 2, 4, 4, 6)]
    for r in raw:
        r[..., 4] = obj
        r[..., 5] = 10.0  # class prob ≈ 1
    log_var = [torch.zeros(batch, 2, 8, 8, 4), torch.zeros(batch, 2, 4, 4, 4)] if gaussian else None
    evidence = [torch.zeros(batch, 2, 8, 8, 2), torch.zeros(batch, 2, 4, 4, 2)] if evidential else None
    return DetectorOutput(raw, log_var, evidence)


def test_flatten_order_and_units():
    model = _stand_in()
    out = _outputs(batch=1)
    out.log_var[1][0, 1, 2, 3] = torch.tensor([0.0, 1.0, 2.0, -1.0])
    flat = flatten_predictions(out, model)
    assert flat.box_xywh.shape == (1, 2 * 64 + 2 * 16, 4)
    index = 2 * 64 + (1 * 4 + 2) * 4 + 3  # level 1, anchor 1, row 2, column 3
    assert torch.allclose(flat.box_xywh[0, index], torch.tensor([3.5 * 16, 2.5 * 16, 48.0, 24.0]))
    assert torch.allclose(flat.var_xywh[0, index], torch.tensor([1.0, math.e, math.e**2, math.exp(-1)]) * 256)


def test_postprocess_thresholds_suppresses_and_sorts():
    model = _stand_in()
    out = _outputs()
    # image 0: two heavily overlapping anchors at level-0 cell (3, 3) and one far away
    out.raw[0][0, 0, 3, 3, 4] = 3.0
    out.raw[0][0, 0, 3, 4, 4] = 2.0  # shifted by one cell (8 px) of an 8 px box: IoU 0 → kept
    out.raw[0][0, 1, 3, 3, 4] = 2.5  # 16×12 box at the same centre as the first: IoU 64/192 = 1/3
    out.evidence[0][0, :, 3, 3] = torch.tensor([50.0, 0.0])
    out.evidence[0][0, 0, 3, 4] = torch.tensor([50.0, 0.0])
    dets = postprocess(out, model, conf_thres=0.25, iou_thres=0.3)
    assert len(dets) == 2
    first, second = dets
    assert second.boxes.shape == (0, 4) and second.conf.shape == (0,)
    # IoU 1/3 > 0.3 suppresses the 16×12 box; the neighbour survives; sorted by confidence
    assert first.boxes.shape == (2, 4)
    assert torch.allclose(first.boxes[0], torch.tensor([24.0, 24.0, 32.0, 32.0]))
    assert torch.allclose(first.boxes[1], torch.tensor([32.0, 24.0, 40.0, 32.0]))
    b_uav = 50 / 52
    assert torch.allclose(first.conf, torch.sigmoid(torch.tensor([3.0, 2.0])) * b_uav)
    assert torch.allclose(first.obj, torch.sigmoid(torch.tensor([3.0, 2.0])))
    assert torch.allclose(first.log_var, torch.full((2, 4), math.log(64.0)))
    # at a looser IoU threshold all three survive
    assert postprocess(out, model, conf_thres=0.25, iou_thres=0.5)[0].boxes.shape == (3, 4)
    assert postprocess(out, model, conf_thres=0.25, iou_thres=0.5, max_det=1)[0].boxes.shape == (1, 4)


def test_confidence_without_evidence_head_uses_class_probability():
    model = _stand_in()
    out = _outputs(batch=1, evidential=False, gaussian=False)
    out.raw[1][0, 0, 1, 1, 4] = 4.0
    out.raw[1][0, 0, 1, 1, 5] = 0.0  # class prob 0.5
    (det,) = postprocess(out, model, conf_thres=0.25)
    assert torch.allclose(det.conf, torch.sigmoid(torch.tensor([4.0])) * 0.5)
    assert det.evidence is None and det.log_var is None
    frame = select_detection(out, model)
    assert frame.detected.tolist() == [True]
    assert torch.isnan(frame.belief).all() and torch.isnan(frame.sigma2).all()
    assert torch.isnan(frame.var_xywh).all()


def test_select_detection_is_top_nms_survivor_and_vacuous_when_empty():
    model = _stand_in()
    gen = torch.Generator().manual_seed(0)
    out = _outputs(batch=3)
    for level in range(2):
        out.raw[level][:2] = torch.randn(out.raw[level][:2].shape, generator=gen) * 2
        out.evidence[level][:2] = torch.rand(out.evidence[level][:2].shape, generator=gen) * 20
        out.log_var[level][:2] = torch.randn(out.log_var[level][:2].shape, generator=gen)
    frame = select_detection(out, model, conf_thres=0.25)
    dets = postprocess(out, model, conf_thres=0.25)
    assert frame.detected.tolist() == [True, True, False]
    for b in range(2):
        top = dets[b]
        xywh = torch.cat(((top.boxes[0, :2] + top.boxes[0, 2:]) / 2, top.boxes[0, 2:] - top.boxes[0, :2]))
        assert torch.allclose(frame.box_xywh[b], xywh, atol=1e-4)
        assert torch.allclose(frame.confidence[b], top.conf[0])
        assert torch.allclose(frame.evidence[b], top.evidence[0])
        alpha_sum = top.evidence[0].sum() + 2
        assert torch.allclose(frame.belief[b], top.evidence[0] / alpha_sum)
        assert torch.allclose(frame.uncertainty[b], 2 / alpha_sum)
        assert torch.allclose(frame.var_xywh[b], top.log_var[0].exp())
    # image 2: every objectness logit at −12 → nothing over 0.25 → vacuous, no box
    assert torch.isnan(frame.box_xywh[2]).all() and torch.isnan(frame.var_xywh[2]).all()
    assert frame.belief[2].tolist() == [0.0, 0.0] and frame.uncertainty[2] == 1.0
    assert frame.evidence[2].tolist() == [0.0, 0.0]
    assert frame.sigma2[2] == math.inf and frame.objectness[2] == 0 and frame.confidence[2] == 0
    # a batch with no candidate at all: empty detection lists, all frames vacuous
    empty = _outputs(batch=2)
    assert [d.boxes.shape for d in postprocess(empty, model)] == [(0, 4), (0, 4)]
    frame = select_detection(empty, model)
    assert not frame.detected.any() and (frame.uncertainty == 1).all() and (frame.sigma2 == math.inf).all()


def test_sigma2_convention_and_unit_invariance():
    box = torch.tensor([[10.0, 20.0, 4.0, 8.0]])
    var = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    expected = (1 / 16 + 2 / 64 + 3 / 16 + 4 / 64) / 4
    assert torch.allclose(sigma2_from_variances(var, box), torch.tensor([expected]))
    for k in (1e-3, 0.5, 7.0, 1e3):
        assert torch.allclose(sigma2_from_variances(var * k**2, box * k), torch.tensor([expected]))


def test_select_detection_sigma2_level_and_letterbox_invariant():
    model = _stand_in()
    out = _outputs(batch=2)
    log_var = torch.tensor([0.3, -0.2, 0.1, 0.5])
    # same raw box and log-variance on level 0 (image 0) and level 1 (image 1): σ̂² must agree
    out.raw[0][0, 0, 2, 2, 4] = 5.0
    out.raw[1][1, 0, 1, 1, 4] = 5.0
    out.log_var[0][0, 0, 2, 2] = log_var
    out.log_var[1][1, 0, 1, 1] = log_var
    out.evidence[0][0, 0, 2, 2] = torch.tensor([9.0, 1.0])
    out.evidence[1][1, 0, 1, 1] = torch.tensor([9.0, 1.0])
    model.anchors_px[1, 0] = model.anchors_px[0, 0] * 2  # same box in grid units on both levels
    frame = select_detection(out, model)
    assert torch.allclose(frame.sigma2[0], frame.sigma2[1])
    # mapping to the original image (ratio 0.5, pads) changes boxes and variances, not σ̂²
    ratio, pad = (0.5, 0.5), (3.0, 7.0)
    mapped = select_detection(out, model, ratio=ratio, pad=pad)
    assert torch.allclose(mapped.sigma2, frame.sigma2)
    assert torch.allclose(mapped.var_xywh, frame.var_xywh / 0.25)
    assert torch.allclose(mapped.box_xywh[:, 2:], frame.box_xywh[:, 2:] / 0.5)
    assert torch.allclose(mapped.box_xywh[:, :2], (frame.box_xywh[:, :2] - torch.tensor(pad)) / 0.5)
    assert torch.allclose(mapped.sigma2, sigma2_from_variances(mapped.var_xywh, mapped.box_xywh))
    with pytest.raises(ValueError, match="both ratio and pad"):
        select_detection(out, model, ratio=ratio)
