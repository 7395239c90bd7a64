"""Fusion methods on paired records: hand-made frames with known answers, and equality with fuse()."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from record_factory import GT, SHIFT, make_records, theta_frames

from uavfuse.errors import ConfigError
from uavfuse.evaluation.scoring import calibrate_theta, score_candidates, split_metrics
from uavfuse.evidential import Opinion, fuse
from uavfuse.fusion.methods import METHODS, Method, apply_method
from uavfuse.records.paired import pair_records


@pytest.fixture
def paired():
    ir = make_records(
        [
            (GT, (GT, 0.9, 0.0, 0.02, 0.9)),  # 0: both detect, IR exact with lower sigma2
            (GT, (SHIFT, 0.6, 0.1, 0.05, 0.8)),  # 1: both detect, RGB better (lower sigma2)
            (GT, None),  # 2: only RGB detects
            (None, None),  # 3: neither detects, absent everywhere
            (None, (GT, 0.5, 0.3, 0.01, 0.5)),  # 4: IR false positive; RGB GT present, RGB misses
        ]
    )
    rgb = make_records(
        [
            (GT, (SHIFT, 0.8, 0.1, 0.04, 0.9)),
            (GT, (GT, 0.7, 0.0, 0.01, 0.9)),
            (GT, (GT, 0.4, 0.2, 0.03, 0.7)),
            (None, None),
            (GT, None),
        ]
    )
    return pair_records({"infrared": ir, "visible": rgb})


def test_dms_box_source_and_gt_of_the_chosen_modality(paired):
    out = apply_method(Method("abf"), paired)
    # visible is index 0, infrared index 1 in the fusion order
    assert out.modalities == ("visible", "infrared")
    np.testing.assert_array_equal(out.source, [1, 0, 0, -1, 1])
    scored = score_candidates(out, paired)
    np.testing.assert_array_equal(scored.present, [True, True, True, False, True])
    np.testing.assert_allclose(scored.iou, [1.0, 1.0, 1.0, 0.0, 0.0])
    # frame 4: the IR box is scored against IR GT, which marks the target absent -> IoU 0
    np.testing.assert_array_equal(scored.source_present, [True, True, True, False, False])


def test_vacuous_views(paired):
    out = apply_method(Method("abf"), paired)
    # frame 2: IR vacuous -> ABF keeps RGB's direction with more uncertainty: b = b_rgb / (1 + u_rgb)
    np.testing.assert_allclose(out.belief[2], np.array([0.4, 0.2]) / 1.4)
    np.testing.assert_allclose(out.uncertainty[2], 2 * 0.4 / 1.4)
    np.testing.assert_allclose(out.belief[3], [0.0, 0.0])  # both vacuous
    assert out.uncertainty[3] == 1.0


def test_naive_and_gate_signal(paired):
    out = apply_method(Method("naive"), paired)
    np.testing.assert_allclose(out.belief[0], [0.85, 0.05])
    np.testing.assert_allclose(out.gate_signal, 1 - out.belief[:, 0])


def test_single_streams(paired):
    ir = apply_method(Method("ir"), paired)
    np.testing.assert_array_equal(ir.source, [0, 0, -1, -1, 0])
    np.testing.assert_allclose(ir.gate_signal, ir.uncertainty)
    np.testing.assert_allclose(ir.score[0], 0.9 + 0.1 / 2)


def test_dms_uses_selected_stream_opinion_and_negative_sigma2(paired):
    out = apply_method(Method("dms"), paired)
    np.testing.assert_allclose(out.belief[1], [0.7, 0.0])  # RGB chosen
    np.testing.assert_allclose(out.score[:3], [-0.02, -0.01, -0.03])
    assert out.uncertainty[3] == 1.0


def test_gated_needs_a_gate_and_uses_it(paired):
    with pytest.raises(ConfigError, match="gate"):
        apply_method(Method("gated"), paired)
    out = apply_method(Method("gated"), paired, gate=lambda b_rgb, b_ir: torch.full(b_rgb.shape[:-1], 0.25))
    np.testing.assert_allclose(out.belief[0], 0.25 * np.array([0.8, 0.1]) + 0.75 * np.array([0.9, 0.0]))


def test_objectness_encoding_moves_belief(paired):
    out = apply_method(Method("ir", encoding="objectness"), paired)
    np.testing.assert_allclose(out.belief[0], [0.81, 0.09])
    np.testing.assert_allclose(out.belief[2], [0.0, 0.0])
    with pytest.raises(ConfigError, match="encoding"):
        apply_method(Method("ir", encoding="bogus"), paired)


def test_unknown_method():
    with pytest.raises(ConfigError, match="unknown method"):
        apply_method(Method("vote"), None)


def test_a_method_is_one_checked_frozen_value():
    method = Method("dbf", 2, "objectness")
    assert method == Method("dbf", 2.0, "objectness") and isinstance(method.lam, float)
    assert {method: 0.4}[Method("dbf", 2.0, "objectness")] == 0.4  # keys θ_cls and results
    assert Method("abf") == Method("abf", 1.0, "vacuous")
    with pytest.raises(AttributeError):
        method.lam = 3.0
    for lam in (0, -1.0, float("inf"), float("nan"), True, "1"):
        with pytest.raises(ConfigError, match="λ must be a finite number > 0"):
            Method("dbf", lam)


def test_metrics_on_hand_made_frames(paired):
    out = apply_method(Method("abf"), paired)
    scored = score_candidates(out, paired)
    m = split_metrics(out, scored, paired, theta=0.95)
    # emitted: frames 0, 1, 2 (b_uav > b_bg, u < .95); frame 4: IR FP has b_uav .5 > .3 -> emitted, IoU 0
    # Acc: (1 + 1 + 1 + 1 (frame 3 absent, empty) + 0) / 5, no empty present frame -> no penalty
    assert m["acc"] == pytest.approx(0.8)
    assert m["miou"] == pytest.approx(3 / 4)
    # AP@0.5: 4 GT; ABF's P(uav) = b + u / 2 per candidate: frame 0 .85 + .05 = .9 (TP), frame 1
    # .65 + .15 = .8 (TP), frame 4 (.5, .3 | .2) with a vacuous RGB: (.5 + .2) / 1.2 = .5833 (FP), frame 2
    # (.4 + .4) / 1.4 = .5714 (TP). Precision 1, 1, 2/3, 3/4 at recall .25, .5, .5, .75; COCO's envelope
    # is 1 at the 51 recall points 0..0.50, 0.75 at the 25 points 0.51..0.75, 0 beyond.
    np.testing.assert_allclose(out.score[[0, 1, 4, 2]], [0.9, 0.8, 0.7 / 1.2, 0.8 / 1.4], rtol=1e-12)
    assert m["ap50"] == pytest.approx((51 + 25 * 0.75) / 101)
    assert m["precision"] == pytest.approx(1.0) and m["recall"] == pytest.approx(1.0)
    assert m["specificity"] == 1.0  # the one absent frame (3) is reported absent


def test_theta_calibration_prefers_the_largest_tied_theta(paired):
    out = apply_method(Method("dbf"), paired)
    scored = score_candidates(out, paired)
    theta, curve = calibrate_theta(out, scored, paired, "antiuav")
    assert curve.shape == (19,)
    assert curve[-1] == curve.max() and theta == pytest.approx(0.95)


def test_theta_calibration_finds_an_interior_optimum():
    paired = theta_frames(0.62)  # Acc 1 exactly for θ in 0.35..0.60, lower on either side
    out = apply_method(Method("ir"), paired)
    theta, curve = calibrate_theta(out, score_candidates(out, paired), paired, "antiuav")
    assert theta == pytest.approx(0.60)
    np.testing.assert_allclose(curve, [0.3] * 6 + [1.0] * 6 + [0.5] * 7)


@settings(max_examples=25, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.sampled_from(["naive", "abf", "dbf", "dbf_doc"]),
    st.sampled_from([0.25, 1, 4]),
)
def test_fusing_records_equals_fuse_frame_by_frame(seed, method, lam):
    rng = np.random.default_rng(seed)

    def random_rows():
        rows = []
        for _ in range(6):
            if rng.random() < 0.3:
                rows.append((GT, None))
            else:
                b = rng.dirichlet([1, 1, 1])
                rows.append((GT, (GT, b[0], b[1], rng.random(), rng.random())))
        return rows

    paired = pair_records({"infrared": make_records(random_rows()), "visible": make_records(random_rows())})
    out = apply_method(Method(method, lam), paired)
    for t in range(paired.num_frames):
        views = [
            Opinion(torch.tensor(paired.stream(m).belief[t]), torch.tensor(paired.stream(m).uncertainty[t]))
            for m in ("visible", "infrared")
        ]
        ref = fuse(method, views, lam=lam)
        np.testing.assert_allclose(out.belief[t], ref.belief.numpy(), atol=1e-12)
        np.testing.assert_allclose(out.uncertainty[t], ref.uncertainty.numpy(), atol=1e-12)


def test_every_method_runs(paired):
    gate = lambda b_rgb, b_ir: torch.full(b_rgb.shape[:-1], 0.5)  # noqa: E731
    for method in METHODS:
        out = apply_method(Method(method), paired, gate=gate)
        m = split_metrics(out, score_candidates(out, paired), paired, theta=0.5)
        assert set(m) >= {"ap50", "map", "miou", "acc", "ause", "ece", "auroc_cls"}
