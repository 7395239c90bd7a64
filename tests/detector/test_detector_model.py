"""YOLOv5 network: reference parameter counts, official key names, shapes, heads, checkpoints, FLOPs."""

import math
import warnings

import numpy as np
import pytest
import torch
from torch import nn

from uavfuse.detector.anchors import default_anchors
from uavfuse.detector.checkpoint import load_yolov5_state_dict
from uavfuse.detector.layers import Conv
from uavfuse.detector.model import YOLOv5, count_parameters, flops, inference_copy
from uavfuse.errors import ConfigError

BN = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")


@pytest.fixture(scope="module")
def yolov5s():
    torch.manual_seed(0)
    return YOLOv5.variant("s")


@pytest.fixture(scope="module")
def yolov5n():
    torch.manual_seed(0)
    return YOLOv5.variant("n")


def tiny(**kw):
    return YOLOv5.variant("tiny", **kw)


def official_v5n_keys():
    """Official YOLOv5n v7.0 state_dict key names, in order, written from the reference's module naming."""

    def conv(p):
        return [f"{p}.conv.weight"] + [f"{p}.bn.{s}" for s in BN]

    # layer: "conv", "sppf" or the C3 repeat count at depth 0.33 (3→1, 6→2, 9→3); 11, 12, 15, 16, 19, 22 have
    # no parameters (Upsample, Concat).
    spec = {0: "conv", 1: "conv", 2: 1, 3: "conv", 4: 2, 5: "conv", 6: 3, 7: "conv", 8: 1, 9: "sppf"}
    spec |= {10: "conv", 13: 1, 14: "conv", 17: 1, 18: "conv", 20: 1, 21: "conv", 23: 1}
    keys = []
    for i, s in spec.items():
        p = f"model.{i}"
        if s == "conv":
            keys += conv(p)
        elif s == "sppf":
            keys += conv(f"{p}.cv1") + conv(f"{p}.cv2")
        else:
            keys += conv(f"{p}.cv1") + conv(f"{p}.cv2") + conv(f"{p}.cv3")
            for j in range(s):
                keys += conv(f"{p}.m.{j}.cv1") + conv(f"{p}.m.{j}.cv2")
    return keys + ["model.24.anchors"] + [f"model.24.m.{j}.{w}" for j in range(3) for w in ("weight", "bias")]


# ---------------------------------------------------------------- architecture and parameter counts


def test_reference_parameter_counts(yolov5s, yolov5n):
    assert count_parameters(yolov5s) == 7_022_326
    assert count_parameters(yolov5n) == 1_765_270
    # nc = 80 gives the published v7.0 totals (7,235,389 and 1,872,157)
    assert count_parameters(YOLOv5.variant("n", num_classes=80)) == 1_872_157


def test_heads_add_exactly_their_parameters(yolov5n):
    base = count_parameters(yolov5n)
    # yolov5n head inputs 64 + 128 + 256 = 448 channels, 3 anchors: var 1×1 conv 448·12 + 3·12 weights/biases,
    # evidence 448·6 + 3·6.
    assert count_parameters(YOLOv5.variant("n", gaussian=True)) - base == 448 * 12 + 36 == 5412
    assert count_parameters(YOLOv5.variant("n", evidential=True)) - base == 448 * 6 + 18 == 2706
    assert count_parameters(YOLOv5.variant("n", gaussian=True, evidential=True)) - base == 5412 + 2706


def test_official_key_names_and_shapes(yolov5n):
    sd = yolov5n.state_dict()
    assert list(sd) == official_v5n_keys()
    expected_shapes = {
        "model.0.conv.weight": (16, 3, 6, 6),
        "model.0.bn.num_batches_tracked": (),
        "model.2.cv1.conv.weight": (16, 32, 1, 1),
        "model.2.m.0.cv1.conv.weight": (16, 16, 1, 1),
        "model.4.m.1.cv2.bn.running_var": (32,),
        "model.8.m.0.cv2.conv.weight": (128, 128, 3, 3),
        "model.9.cv2.bn.bias": (256,),
        "model.23.cv3.conv.weight": (256, 256, 1, 1),
        "model.24.m.0.weight": (18, 64, 1, 1),
        "model.24.m.2.bias": (18,),
        "model.24.anchors": (3, 3, 2),
    }
    for key, shape in expected_shapes.items():
        assert tuple(sd[key].shape) == shape, key
    bn = yolov5n.model[0].bn
    assert (bn.eps, bn.momentum) == (1e-3, 0.03)


def test_head_keys_live_beside_the_official_ones():
    keys = set(tiny(gaussian=True, evidential=True).state_dict())
    extra = keys - set(tiny().state_dict())
    assert extra == {
        f"model.24.{h}.{j}.{w}" for h in ("var", "evi") for j in range(3) for w in ("weight", "bias")
    }


def test_anchors_buffer_in_grid_units_and_strides(yolov5s):
    assert yolov5s.strides.tolist() == [8.0, 16.0, 32.0]
    d = torch.as_tensor(default_anchors(), dtype=torch.float32)
    torch.testing.assert_close(yolov5s.anchors_px, d)
    torch.testing.assert_close(yolov5s.detect.anchors, d / torch.tensor([8.0, 16.0, 32.0]).view(3, 1, 1))
    assert "strides" not in yolov5s.state_dict()
    with pytest.warns(UserWarning, match="flipped"):
        m = tiny(anchors=np.ascontiguousarray(default_anchors()[::-1]))
    torch.testing.assert_close(m.anchors_px, d)


def test_custom_anchors_and_levels():
    a = np.array([[[4, 5], [6, 7]], [[9, 9], [12, 14]]], dtype=float)
    m = tiny(anchors=a, levels=(3, 4))
    assert m.num_anchors == 2 and m.levels == (3, 4)
    torch.testing.assert_close(m.anchors_px, torch.as_tensor(a, dtype=torch.float32))
    out = m(torch.zeros(1, 3, 64, 64))
    assert [tuple(r.shape) for r in out.raw] == [(1, 2, 8, 8, 6), (1, 2, 4, 4, 6)]
    rebuilt = YOLOv5(**m.config)
    assert {k: v.shape for k, v in rebuilt.state_dict().items()} == {
        k: v.shape for k, v in m.state_dict().items()
    }
    torch.testing.assert_close(rebuilt.anchors_px, m.anchors_px)


def test_detect_bias_init_matches_reference(yolov5s):
    d = yolov5s.detect
    for conv, s in zip(d.m, (8, 16, 32), strict=True):
        b = conv.bias.detach().view(3, 6)
        bound = 1 / math.sqrt(conv.in_channels)  # default Conv2d bias init U(−bound, bound) before the offset
        assert torch.all((b[:, 4] - math.log(8 / (640 / s) ** 2)).abs() <= bound)
        assert torch.all((b[:, 5] - math.log(0.6 / 0.01)).abs() <= bound)
        assert torch.all(b[:, :4].abs() <= bound)


# ---------------------------------------------------------------- forward: shapes, placeholders


@pytest.mark.parametrize("levels", [(3, 4, 5), (3, 4)])
@pytest.mark.parametrize("hw", [(640, 640), (512, 640)])
def test_output_shapes_and_strides(levels, hw):
    torch.manual_seed(0)
    m = tiny(gaussian=True, evidential=True, levels=levels).eval()
    with torch.no_grad():
        out = m(torch.randn(1, 3, *hw))
    strides = [2**lv for lv in levels]
    assert m.strides.tolist() == strides
    for name, k in (("raw", 6), ("log_var", 4), ("evidence", 2)):
        shapes = [tuple(t.shape) for t in getattr(out, name)]
        assert shapes == [(1, 3, hw[0] // s, hw[1] // s, k) for s in strides], name


def test_s_forward_on_thermal_frame(yolov5s):
    yolov5s.eval()
    with torch.no_grad():
        out = yolov5s(torch.randn(1, 3, 512, 640))
    assert [tuple(r.shape) for r in out.raw] == [(1, 3, 64, 80, 6), (1, 3, 32, 40, 6), (1, 3, 16, 20, 6)]
    assert out.log_var is None and out.evidence is None


@pytest.mark.parametrize(
    "levels, placeholders, head_channels",
    [((3, 4), range(21, 24), [32, 64]), ((3,), range(18, 24), [32]), ((4, 5), (), [64, 128])],
)
def test_identity_placeholders_are_not_computed(levels, placeholders, head_channels):
    m = tiny(levels=levels)
    assert [i for i, layer in enumerate(m.model) if isinstance(layer, nn.Identity)] == list(placeholders)
    assert len(m.model) == 25 and len(m.detect.m) == len(levels)
    assert [c.in_channels for c in m.detect.m] == head_channels
    assert tuple(m.detect.anchors.shape) == (len(levels), 3, 2)
    assert not any(k.startswith(tuple(f"model.{i}." for i in placeholders)) for k in m.state_dict())
    called = []
    for i in placeholders:
        m.model[i].register_forward_hook(lambda *_, i=i: called.append(i))
    m.model[17].register_forward_hook(lambda *_: called.append(17))
    m(torch.zeros(1, 3, 64, 64))
    assert called == [17]


def test_forward_rejects_bad_input():
    m = tiny()
    with pytest.raises(ValueError, match="multiples of 32"):
        m(torch.zeros(1, 3, 48, 64))
    with pytest.raises(ValueError, match="expected input"):
        m(torch.zeros(1, 1, 64, 64))


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"levels": (5, 3)}, "levels"),
        ({"levels": (2, 3)}, "levels"),
        ({"levels": ()}, "levels"),
        ({"anchors": np.ones((2, 3, 2))}, "anchors"),
        ({"anchors": -np.ones((3, 3, 2))}, "anchors"),
        ({"evidence_activation": "exp"}, "evidence_activation"),
        ({"num_classes": 0}, "num_classes"),
    ],
)
def test_constructor_rejects_bad_config(kw, match):
    with pytest.raises(ConfigError, match=match):
        tiny(**kw)
    with pytest.raises(ConfigError, match="variant"):
        YOLOv5.variant("q")


# ---------------------------------------------------------------- heads


def test_gradient_reaches_each_head_and_the_body():
    torch.manual_seed(0)
    m = tiny(gaussian=True, evidential=True)
    x = torch.randn(2, 3, 64, 64)
    groups = m.parameter_groups()
    for output, reached, untouched in (
        ("raw", {"backbone", "detect"}, {"var", "evidence"}),
        ("log_var", {"backbone", "var"}, {"detect", "evidence"}),
        ("evidence", {"backbone", "evidence"}, {"detect", "var"}),
    ):
        m.zero_grad(set_to_none=True)
        sum(t.square().mean() + t.mean() for t in getattr(m(x), output)).backward()
        for g in reached:
            assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in groups[g]), (output, g)
        for g in untouched:
            assert all(p.grad is None for p in groups[g]), (output, g)


def test_log_var_init_near_zero_bounded_and_fp32_under_autocast():
    torch.manual_seed(0)
    m = tiny(gaussian=True, evidential=True)
    x = torch.randn(2, 3, 64, 64)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = m(x)
    assert out.raw[0].dtype == torch.bfloat16  # autocast is active for the body
    assert all(t.dtype == torch.float32 for t in out.log_var + out.evidence)
    assert max(t.abs().max().item() for t in out.log_var) < 0.1  # near-zero init → σ² ≈ 1
    with torch.no_grad():
        for conv in m.detect.var:
            conv.weight.normal_(0, 50.0)
    lv = torch.cat([t.flatten() for t in m(x).log_var])
    assert lv.abs().max() <= 7.0 and lv.max() > 6.5 and lv.min() < -6.5  # saturates smoothly to ±7
    z = torch.tensor([0.0, 3.0, 50.0], requires_grad=True)
    (7 * torch.tanh(z / 7)).sum().backward()
    assert z.grad[0] == 1.0 and torch.all(z.grad > 0)


@pytest.mark.parametrize("activation, init_value", [("relu", 1.0), ("softplus", math.log1p(math.e))])
def test_evidence_nonnegative_and_small_nonzero_at_init(activation, init_value):
    torch.manual_seed(0)
    m = tiny(evidential=True, evidence_activation=activation)
    x = torch.randn(2, 3, 64, 64)
    ev = torch.cat([t.reshape(-1, 2) for t in m(x).evidence])
    torch.testing.assert_close(ev, torch.full_like(ev, init_value), atol=0.05, rtol=0)
    with torch.no_grad():
        for conv in m.detect.evi:
            conv.weight.normal_(0, 5.0)
    ev = torch.cat([t.reshape(-1, 2) for t in m(x).evidence])
    assert torch.all(ev >= 0)
    assert (ev == 0).any() if activation == "relu" else torch.all(ev > 0)


def test_parameter_groups_partition_and_freezing():
    m = tiny(gaussian=True, evidential=True)
    groups = m.parameter_groups()
    assert list(groups) == ["backbone", "detect", "var", "evidence"]
    ids = [id(p) for g in groups.values() for p in g]
    assert len(ids) == len(set(ids)) and set(ids) == {id(p) for p in m.parameters()}
    m.set_trainable("var")
    assert count_parameters(m, trainable_only=True) == sum(p.numel() for p in groups["var"])
    m.set_trainable("backbone", "detect", "var")
    assert all(not p.requires_grad for p in groups["evidence"])
    assert count_parameters(m, trainable_only=True) == count_parameters(m) - sum(
        p.numel() for p in groups["evidence"]
    )
    with pytest.raises(ConfigError, match="evidence"):
        tiny().group_parameters("evidence")


# ---------------------------------------------------------------- FLOPs


def test_yolov5s_gflops_match_reference(yolov5s):
    # Reference v7.0: 16.5 GFLOPs for nc = 80 at 640²; nc = 1 removes
    # 2·(255 − 18)·(128·80² + 256·40² + 512·20²) = 0.68 GFLOPs of Detect convs → ≈ 15.8.
    assert flops(yolov5s) == pytest.approx(15.8, rel=0.02)


def test_flops_hand_checks():
    m1, m80 = tiny(), tiny(num_classes=80)
    # Detect input channels (32, 64, 128); per-level grid 80², 40², 20² at 640²; 237 more outputs per pixel
    macs = 237 * (32 * 80**2 + 64 * 40**2 + 128 * 20**2)
    assert flops(m80) - flops(m1) == pytest.approx(2 * macs / 1e9, rel=1e-9)
    assert flops(m1, (128, 256)) == pytest.approx(2 * flops(m1, (128, 128)), rel=1e-12)  # ∝ H·W


# ---------------------------------------------------------------- checkpoints


def _randomised(model, seed=1):
    g = torch.Generator().manual_seed(seed)
    sd = {}
    for k, v in model.state_dict().items():
        sd[k] = (
            torch.randint(0, 100, v.shape, generator=g)
            if v.dtype == torch.long
            else torch.rand(v.shape, generator=g)
        )
    return sd


def test_official_state_dict_round_trip(tmp_path, yolov5n):
    sd = _randomised(yolov5n)
    assert list(sd) == official_v5n_keys()
    path = tmp_path / "yolov5n_official.pt"
    torch.save(sd, path)
    m = YOLOv5.variant("n")
    report = load_yolov5_state_dict(m, path, load_anchors=True)
    assert report.loaded == tuple(sorted(sd)) and not (report.skipped or report.missing or report.ignored)
    for k, v in m.state_dict().items():
        torch.testing.assert_close(v, sd[k].to(v.dtype), rtol=0, atol=0)
    # default keeps the model's own anchors; wrapped dicts are accepted
    torch.save({"model": sd}, path)
    m2 = YOLOv5.variant("n")
    report = load_yolov5_state_dict(m2, path)
    assert report.skipped == ("model.24.anchors",)
    torch.testing.assert_close(m2.anchors_px, torch.as_tensor(default_anchors(), dtype=torch.float32))
    torch.save({"state_dict": sd}, path)
    assert load_yolov5_state_dict(YOLOv5.variant("n"), path).loaded == report.loaded


def test_load_other_num_classes_and_new_heads(tmp_path):
    src = tiny(num_classes=80)
    path = tmp_path / "coco.pt"
    torch.save(src.state_dict(), path)
    m = tiny(gaussian=True, evidential=True)
    detect_before = {k: v.clone() for k, v in m.state_dict().items() if k.startswith("model.24.m.")}
    with pytest.warns(UserWarning, match="coco.pt: skipped Detect"):
        report = load_yolov5_state_dict(m, path, load_anchors=True)
    assert set(report.skipped) == set(detect_before)  # anchors have the same shape and are loaded
    assert set(report.missing) == {
        k for k in m.state_dict() if k.startswith(("model.24.var.", "model.24.evi."))
    }
    for k, v in m.state_dict().items():
        if k in detect_before:
            torch.testing.assert_close(v, detect_before[k])
        elif k in src.state_dict():
            torch.testing.assert_close(v, src.state_dict()[k])


def test_load_full_checkpoint_into_fewer_levels(tmp_path):
    path = tmp_path / "full.pt"
    torch.save(tiny().state_dict(), path)
    m = tiny(levels=(3, 4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report = load_yolov5_state_dict(m, path)
    assert report.ignored and all(
        k.startswith(("model.21.", "model.23.", "model.24.m.2.")) for k in report.ignored
    )
    assert {"model.21.conv.weight", "model.24.m.2.weight"} <= set(report.ignored)
    assert report.skipped == ("model.24.anchors",)
    with pytest.warns(UserWarning, match="anchors"):
        load_yolov5_state_dict(m, path, load_anchors=True)
    # levels (4, 5): Detect convs match by index and differ in channels → skipped whole, bias included
    m45 = tiny(levels=(4, 5))
    with pytest.warns(UserWarning, match="skipped Detect"):
        report = load_yolov5_state_dict(m45, path)
    assert set(report.skipped) == {"model.24.anchors"} | {
        f"model.24.m.{j}.{w}" for j in (0, 1) for w in ("weight", "bias")
    }
    assert {"model.24.m.2.weight", "model.24.m.2.bias"} == set(report.ignored)


def test_load_errors_name_the_file(tmp_path, yolov5n):
    path = tmp_path / "ckpt.pt"
    with pytest.raises(ConfigError, match="ckpt.pt: checkpoint file not found"):
        load_yolov5_state_dict(tiny(), path)
    torch.save(yolov5n.state_dict(), path)
    with pytest.raises(ConfigError, match=r"ckpt.pt.*shape mismatch.*model\.0\.conv\.weight"):
        load_yolov5_state_dict(tiny(), path)
    sd = tiny().state_dict()
    torch.save({**sd, "model.3.extra.weight": torch.zeros(1)}, path)
    with pytest.raises(ConfigError, match=r"ckpt.pt.*unknown to the model: model\.3\.extra\.weight"):
        load_yolov5_state_dict(tiny(), path)
    torch.save({k: v for k, v in sd.items() if k != "model.9.cv2.bn.bias"}, path)
    with pytest.raises(ConfigError, match=r"missing from the file: model\.9\.cv2\.bn\.bias"):
        load_yolov5_state_dict(tiny(), path)
    torch.save(tiny(), path)  # a pickled module, as in an official .pt: not weights-only
    with pytest.raises(ConfigError, match="ckpt.pt: not a weights-only state_dict"):
        load_yolov5_state_dict(tiny(), path)
    torch.save([torch.zeros(1)], path)
    with pytest.raises(ConfigError, match="ckpt.pt: expected a state_dict"):
        load_yolov5_state_dict(tiny(), path)


def test_the_inference_copy_folds_batch_norm_and_keeps_the_outputs():
    torch.manual_seed(3)
    model = YOLOv5.variant("tiny", levels=(3, 4), gaussian=True, evidential=True)
    for module in model.modules():  # non-trivial running statistics and affine parameters
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.5, 0.5)
            module.running_var.uniform_(0.5, 2.0)
            torch.nn.init.uniform_(module.weight, 0.5, 1.5)
            torch.nn.init.uniform_(module.bias, -0.2, 0.2)
    model.eval()
    fused = inference_copy(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # the original is untouched
    x = torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        want, got = model(x), fused(x)
    for name in ("raw", "log_var", "evidence"):
        for a, b in zip(getattr(want, name), getattr(got, name), strict=True):
            torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-4)
    activations = [m.act for m in fused.modules() if isinstance(m, Conv)]
    assert activations and all(a.inplace for a in activations if isinstance(a, torch.nn.SiLU))
    assert not any(m.act.inplace for m in model.modules() if isinstance(m, Conv))
    folded_only = inference_copy(model)
    for a in (m.act for m in folded_only.modules() if isinstance(m, Conv)):
        a.inplace = False
    with torch.no_grad():
        out_of_place = folded_only(x)
    for name in ("raw", "log_var", "evidence"):  # in place is the same function, bit for bit
        for a, b in zip(getattr(out_of_place, name), getattr(got, name), strict=True):
            torch.testing.assert_close(b, a, rtol=0, atol=0)
