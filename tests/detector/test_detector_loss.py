"""DetectionLoss: hand-computed components, stage switches, EDL sampling, edge cases, overfitting."""

import math
from types import SimpleNamespace

import pytest
import torch
import torch.nn.functional as F

from uavfuse.detector.assign import build_targets
from uavfuse.detector.boxes import ciou, decode_level, decode_wh, decode_xy, xywh_to_xyxy
from uavfuse.detector.loss import STAGE_COMPONENTS, DetectionLoss, select_evidential_anchors
from uavfuse.detector.model import DetectorOutput, YOLOv5
from uavfuse.errors import ConfigError
from uavfuse.evidential import edl_loss

ALL = ("box", "obj", "cls", "var", "evi")


def _geometry(levels=1, num_classes=1):
    strides = torch.tensor([8.0, 16.0][:levels])
    anchors = torch.tensor([[[8.0, 8.0]], [[64.0, 64.0]]])[:levels]
    return SimpleNamespace(strides=strides, anchors_px=anchors, num_classes=num_classes)


def _outputs(levels=1, batch=2, num_classes=1, seed=0, heads=True):
    """Random leaf outputs for a 64×64 input, one anchor per level."""
    gen = torch.Generator().manual_seed(seed)
    grids = [(8, 8), (4, 4)][:levels]
    raw = [torch.randn(batch, 1, h, w, 5 + num_classes, generator=gen).requires_grad_() for h, w in grids]
    if not heads:
        return DetectorOutput(raw, None, None)
    log_var = [(torch.randn(batch, 1, h, w, 4, generator=gen) * 0.5).requires_grad_() for h, w in grids]
    evidence = [(torch.rand(batch, 1, h, w, 2, generator=gen) * 5).requires_grad_() for h, w in grids]
    return DetectorOutput(raw, log_var, evidence)


# one target centred in cell (row 3, column 2) of the stride-8 grid: no neighbour cells (frac = 0.5)
ONE_TARGET = torch.tensor([[0.0, 0.0, 20.0, 28.0, 8.0, 8.0]])


def test_single_positive_matches_hand_formula():
    geo, out = _geometry(), _outputs()
    loss = DetectionLoss.from_model(geo, components=("box", "obj", "cls", "var"))
    total, parts = loss(out, ONE_TARGET)
    p = out.raw[0][0, 0, 3, 2].detach()
    pbox = torch.cat((decode_xy(p[:2]), decode_wh(p[2:4], torch.tensor([1.0, 1.0]))))
    tbox = torch.tensor([0.5, 0.5, 1.0, 1.0])
    c = ciou(pbox, tbox)
    tobj = torch.zeros(2, 1, 8, 8)
    tobj[0, 0, 3, 2] = c.clamp(min=0)
    box = 0.05 * 3 * (1 - c)
    obj = (
        1.0
        * (64 / 640) ** 2
        * 3
        * 4.0
        * F.binary_cross_entropy_with_logits(out.raw[0][..., 4].detach(), tobj)
    )
    lv = out.log_var[0][0, 0, 3, 2].detach()
    var = 0.1 * 0.5 * ((tbox - pbox) ** 2 * torch.exp(-lv) + lv).sum()
    assert parts["box"] == pytest.approx(float(box), rel=1e-5)
    assert parts["obj"] == pytest.approx(float(obj), rel=1e-5)
    assert parts["var"] == pytest.approx(float(var), rel=1e-5)
    assert parts["cls"] == 0 and parts["evi"] == 0  # nc = 1: no class term, as the reference
    assert float(total.detach()) == pytest.approx(2 * float(box + obj + var), rel=1e-5)  # × batch size


def test_class_term_and_level_scaling():
    geo, out = _geometry(levels=2, num_classes=3), _outputs(levels=2, num_classes=3)
    targets = torch.tensor([[1.0, 2.0, 20.0, 28.0, 8.0, 8.0]])  # the 64 px level-1 anchor fails the ratio
    _, parts = DetectionLoss.from_model(geo, img_size=320)(out, targets)
    p = out.raw[0][1, 0, 3, 2].detach()
    cls = 0.5 * 3 / 80 * 3 / 2 * F.binary_cross_entropy_with_logits(p[5:], torch.tensor([0.0, 0.0, 1.0]))
    assert parts["cls"] == pytest.approx(float(cls), rel=1e-5)
    c = ciou(
        torch.cat((decode_xy(p[:2]), decode_wh(p[2:4], torch.ones(2)))), torch.tensor([0.5, 0.5, 1.0, 1.0])
    )
    assert parts["box"] == pytest.approx(float(0.05 * 1.5 * (1 - c)), rel=1e-5)
    tobj0 = torch.zeros(2, 1, 8, 8)
    tobj0[1, 0, 3, 2] = c.clamp(min=0)
    bce0 = F.binary_cross_entropy_with_logits(out.raw[0][..., 4].detach(), tobj0)
    bce1 = F.binary_cross_entropy_with_logits(out.raw[1][..., 4].detach(), torch.zeros(2, 1, 4, 4))
    obj = 1.0 * (320 / 640) ** 2 * 1.5 * (4.0 * bce0 + 1.0 * bce1)  # balance [4.0, 1.0] for 2 levels
    assert parts["obj"] == pytest.approx(float(obj), rel=1e-5)


def test_exact_predictions_give_zero_box_loss_and_unit_objectness_targets():
    geo = _geometry(levels=2)
    geo.anchors_px = torch.tensor([[[8.0, 8.0]], [[16.0, 16.0]]])
    out = _outputs(levels=2, heads=False)
    targets = torch.tensor([[0.0, 0.0, 18.0, 30.0, 10.0, 12.0], [1.0, 0.0, 41.0, 13.0, 14.0, 9.0]])
    assignments = build_targets(targets, [(8, 8), (4, 4)], geo.strides, geo.anchors_px)
    with torch.no_grad():
        for raw, a in zip(out.raw, assignments, strict=True):
            xy = torch.logit((a.box[:, :2] + 0.5) / 2)
            wh = torch.logit(torch.sqrt(a.box[:, 2:] / a.anchor_wh) / 2)
            raw[a.image, a.anchor, a.gj, a.gi, :4] = torch.cat((xy, wh), 1)
    assert sum(a.image.numel() for a in assignments) > 4  # neighbours on both levels
    _, parts = DetectionLoss.from_model(geo)(out, targets)
    assert float(parts["box"]) < 1e-5
    bce = []
    for raw, a in zip(out.raw, assignments, strict=True):
        tobj = torch.zeros(raw.shape[:4])
        tobj[a.image, a.anchor, a.gj, a.gi] = 1.0
        bce.append(F.binary_cross_entropy_with_logits(raw[..., 4].detach(), tobj))
    expected = (64 / 640) ** 2 * 1.5 * (4.0 * bce[0] + 1.0 * bce[1])
    assert parts["obj"] == pytest.approx(float(expected), rel=1e-4)


def test_no_targets_zero_size_and_extreme_boxes_stay_finite():
    geo = _geometry(levels=2)
    cases = {
        "none": torch.zeros(0, 6),
        "zero": torch.tensor([[0.0, 0.0, 20.0, 20.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0, 5.0]]),
        "extreme": torch.tensor(
            [[0.0, 0.0, 0.0, 64.0, 1e-4, 1e-4], [1.0, 0.0, 64.0, 0.0, 1e5, 1e5], [1.0, 0, 32, 32, 9, 30]]
        ),
    }
    for name, targets in cases.items():
        out = _outputs(levels=2, seed=3)
        with torch.no_grad():
            out.raw[0][0, ..., :5] = 60.0
            out.raw[1][1, ..., :5] = -60.0
            out.log_var[0][0] = 7.0
            out.log_var[1][1] = -7.0
            out.evidence[0][0] = 1e6
        loss = DetectionLoss.from_model(geo, components=ALL)
        total, parts = loss(out, targets, kl_weight=1.0)
        total.backward()
        assert torch.isfinite(total), name
        assert all(torch.isfinite(v) for v in parts.values()), name
        for t in (*out.raw, *out.log_var, *out.evidence):
            assert t.grad is None or torch.isfinite(t.grad).all(), name
        if name != "extreme":
            assert parts["box"] == 0 and parts["var"] == 0, name  # nothing assigned
            assert parts["obj"] > 0 and parts["evi"] > 0, name  # background still trains


def test_stage_components_switch_terms_and_gradients():
    geo = _geometry(levels=2)
    targets = torch.tensor([[0.0, 0.0, 18.0, 30.0, 10.0, 12.0], [1.0, 0.0, 41.0, 13.0, 14.0, 9.0]])
    for stage, components in STAGE_COMPONENTS.items():
        out = _outputs(levels=2)
        total, parts = DetectionLoss.from_model(geo, components=components)(out, targets, kl_weight=0.3)
        total.backward()
        for name in ALL:
            assert (parts[name] != 0) == (name in components and name != "cls"), (stage, name)
        assert (out.log_var[0].grad is not None) == ("var" in components), stage
        assert (out.evidence[0].grad is not None) == ("evi" in components), stage
        assert (out.raw[0].grad is not None) == (stage != "evidential"), stage


def test_missing_heads_and_bad_configuration_raise():
    geo, out = _geometry(), _outputs(heads=False)
    with pytest.raises(ConfigError, match="Gaussian head"):
        DetectionLoss.from_model(geo, components=("box", "var"))(out, ONE_TARGET)
    with pytest.raises(ConfigError, match="evidential head"):
        DetectionLoss.from_model(geo, components=("evi",))(out, ONE_TARGET, kl_weight=1.0)
    with pytest.raises(ConfigError, match="kl_weight"):
        DetectionLoss.from_model(geo, components=("evi",))(_outputs(), ONE_TARGET)
    with pytest.raises(ConfigError, match="subset"):
        DetectionLoss.from_model(geo, components=("box", "iou"))
    # the baseline loss runs without heads and ignores heads that are present
    for outputs in (out, _outputs()):
        _, parts = DetectionLoss.from_model(geo)(outputs, ONE_TARGET)
        assert parts["var"] == 0 and parts["evi"] == 0 and parts["box"] > 0


def _sampling_case(batch=2):
    """One level, stride 8, 4×4 grid, one 8 px anchor; target in cell (2, 2) of image 0 only."""
    targets = torch.tensor([[0.0, 0.0, 20.0, 20.0, 8.0, 8.0]])
    assignments = build_targets(targets, [(4, 4)], torch.tensor([8.0]), torch.tensor([[[8.0, 8.0]]]))
    obj = torch.linspace(-5, -4, 16).repeat(batch, 1)
    far = torch.tensor([100.0, 100.0, 104.0, 104.0])
    boxes = far.repeat(batch, 16, 1)
    obj[0, 10] = 9.0  # the positive (row 2, column 2 → 2·4 + 2)
    obj[0, 5], boxes[0, 5] = 8.0, torch.tensor([16.0, 16.0, 24.0, 24.0])  # frames the target: ignored
    obj[0, 3], obj[0, 7] = 7.0, 6.0  # the two hardest eligible negatives
    obj[1, 12], obj[1, 1] = 3.0, 2.0
    return assignments, obj, boxes, targets


def test_evidential_sampling_positives_hard_random_and_empty_frames():
    assignments, obj, boxes, targets = _sampling_case()
    gen = torch.Generator().manual_seed(0)
    s = select_evidential_anchors(assignments, [(4, 4)], 1, obj, boxes, targets, generator=gen)
    pos = s.label == 0
    assert s.image[pos].tolist() == [0] and s.anchor[pos].tolist() == [10]
    neg0 = set(s.anchor[(s.label == 1) & (s.image == 0)].tolist())
    assert len(neg0) == 3 and {3, 7} <= neg0 and not neg0 & {5, 10}  # 1:3, ceil(1.5) = 2 hardest
    neg1 = set(s.anchor[(s.label == 1) & (s.image == 1)].tolist())
    assert len(neg1) == 3 and {12, 1} <= neg1  # empty frame: 3 × mean positives (1)
    again = select_evidential_anchors(
        assignments, [(4, 4)], 1, obj, boxes, targets, generator=torch.Generator().manual_seed(0)
    )
    assert torch.equal(again.anchor, s.anchor)
    # a batch without any target: 3 × 3 negatives per frame, no positives
    empty = [a._replace(**{k: v[:0] for k, v in a._asdict().items()}) for a in assignments]
    s = select_evidential_anchors(empty, [(4, 4)], 1, obj, boxes, torch.zeros(0, 6))
    assert (s.label == 1).all() and torch.bincount(s.image).tolist() == [9, 9]


def test_evidential_term_is_class_balanced_mean():
    geo, out = _geometry(), _outputs(seed=5)
    targets = torch.tensor([[0.0, 0.0, 20.0, 28.0, 8.0, 8.0], [0.0, 0.0, 44.0, 12.0, 9.0, 7.0]])
    loss = DetectionLoss.from_model(geo, components=("evi",), generator=torch.Generator().manual_seed(1))
    _, parts = loss(out, targets, kl_weight=0.4)
    # replay the same sampling
    assignments = build_targets(targets, [(8, 8)], geo.strides, geo.anchors_px)
    raw = out.raw[0].detach()
    boxes = xywh_to_xyxy(decode_level(raw[..., :4], 8.0, geo.anchors_px[0])).reshape(2, -1, 4)
    s = select_evidential_anchors(
        assignments,
        [(8, 8)],
        1,
        raw[..., 4].reshape(2, -1),
        boxes,
        targets,
        generator=torch.Generator().manual_seed(1),
    )
    evidence = out.evidence[0].detach().reshape(2, -1, 2)[s.image, s.anchor]
    uav = edl_loss(evidence[s.label == 0], s.label[s.label == 0], kl_weight=0.4)
    bg = edl_loss(evidence[s.label == 1], s.label[s.label == 1], kl_weight=0.4)
    # image 0: 2 positives, 6 negatives; empty image 1: 3 × 2 negatives
    assert int((s.label == 0).sum()) == 2 and int((s.label == 1).sum()) == 12
    assert parts["evi"] == pytest.approx(float((uav + bg) / 2), rel=1e-5)


def test_non_uav_positives_are_background_for_the_evidential_head():
    targets = torch.tensor([[0.0, 1.0, 20.0, 20.0, 8.0, 8.0]])
    assignments = build_targets(targets, [(4, 4)], torch.tensor([8.0]), torch.tensor([[[8.0, 8.0]]]))
    obj, boxes = torch.zeros(1, 16), torch.full((1, 16, 4), 100.0)
    s = select_evidential_anchors(assignments, [(4, 4)], 1, obj, boxes, targets)
    assert (s.label == 1).all() and 10 in s.anchor.tolist() and len(s.anchor) == 4


def test_half_precision_predictions_give_fp32_loss():
    geo, out = _geometry(), _outputs()
    half = DetectorOutput([r.detach().bfloat16() for r in out.raw], out.log_var, out.evidence)
    total, parts = DetectionLoss.from_model(geo, components=ALL)(half, ONE_TARGET, kl_weight=1.0)
    assert total.dtype == torch.float32 and all(v.dtype == torch.float32 for v in parts.values())


def test_tiny_yolov5_overfits_two_images():
    """50 AdamW steps on two 64×64 images cut the baseline loss by more than 3× (~1–2 s; about 4–6×
    over seeds 0–2). The baseline stage, because the Gaussian NLL is unbounded below."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny convolutions: extra threads only add contention
    try:
        torch.manual_seed(0)
        model = YOLOv5.variant("tiny", levels=(3, 4))
        images = torch.rand(2, 3, 64, 64) * 0.2
        images[0, :, 10:22, 30:44] = 0.9
        images[1, :, 40:56, 8:20] = 0.9
        targets = torch.tensor([[0.0, 0.0, 37.0, 16.0, 14.0, 12.0], [1.0, 0.0, 14.0, 48.0, 12.0, 16.0]])
        loss_fn = DetectionLoss.from_model(model, components=STAGE_COMPONENTS["baseline"])
        optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
        model.train()
        losses, boxes = [], []
        for _ in range(50):
            total, parts = loss_fn(model(images), targets)
            optimizer.zero_grad()
            total.backward()
            optimizer.step()
            losses.append(float(total.detach()))
            boxes.append(float(parts["box"]))
    finally:
        torch.set_num_threads(threads)
    assert all(math.isfinite(v) for v in losses)
    assert min(losses[-5:]) < losses[0] / 3
    assert min(boxes[-5:]) < boxes[0] / 2


def test_a_batch_without_targets_still_backpropagates_into_the_variance_head():
    """The Gaussian head warm-up trains the variance head alone: a batch with no assigned target (all
    absent, or every box filtered) must give a zero loss on its graph, not a tensor autograd rejects."""
    out = _outputs(levels=2)
    frozen = DetectorOutput([r.detach() for r in out.raw], out.log_var, None)  # only log σ² trains
    loss = DetectionLoss.from_model(_geometry(levels=2), components=STAGE_COMPONENTS["gaussian"])
    total, parts = loss(frozen, torch.zeros(0, 6))
    assert parts["var"] == 0 and parts["obj"] > 0 and total.requires_grad
    total.backward()
    assert all(lv.grad is not None and not lv.grad.any() for lv in out.log_var)
