"""Rendering: determinism, attribute effects on the right modality only, boxes agree with the pixels."""

import numpy as np
import pytest

from uavfuse.data.synth.config import as_synth_config
from uavfuse.data.synth.sequence import generate_sequence

BASE = {
    "n_frames": [16, 16],
    "visible": {"width": 192, "height": 108},
    "infrared": {"width": 160, "height": 128},
    "target": {"size_px": [12.0, 20.0], "light_share": 0.0},
    "attributes": {"fm_speed": 0.04, "tc": 0.0, "li": 0.0, "lr": 0.0},
    "thermal": {"target_delta": [80.0, 80.0], "building": [60.0, 90.0]},
    "scene": {"clouds": [1, 2], "birds": [1, 1]},
}


def cfg_with(**sections):
    merged = {k: dict(v) if isinstance(v, dict) else v for k, v in BASE.items()}
    for key, value in sections.items():
        merged[key] = {**merged.get(key, {}), **value}
    return as_synth_config(merged)


def render(cfg, index=0, split="train"):
    return generate_sequence(cfg, split, index, render=True)


def test_same_seed_identical_frames_other_seed_different():
    a, b = render(cfg_with()), render(cfg_with())
    for m in ("visible", "infrared"):
        np.testing.assert_array_equal(a.frames[m], b.frames[m])
        assert a.frames[m].dtype == np.uint8
    ir = a.frames["infrared"]
    assert (ir[..., 0] == ir[..., 1]).all() and (ir[..., 0] == ir[..., 2]).all()  # gray as 3 channels
    c = render(as_synth_config({**BASE, "seed": 1}))
    assert not np.array_equal(a.frames["visible"][0], c.frames["visible"][0])


def test_low_illumination_darkens_and_adds_noise_to_rgb_only():
    for index in range(2):
        normal = render(cfg_with(), index)
        dark = render(cfg_with(attributes={"li": 1.0}), index)
        assert dark.attributes["LI"] and not normal.attributes["LI"]
        np.testing.assert_array_equal(dark.frames["infrared"], normal.frames["infrared"])
        for m in ("visible", "infrared"):
            np.testing.assert_array_equal(dark.labels[m].boxes, normal.labels[m].boxes)
        gain = dark.plan.conditions.li_gain
        v_dark = dark.frames["visible"].astype(np.float64)
        v_norm = normal.frames["visible"].astype(np.float64)
        ratio = v_dark.mean() / v_norm.mean()
        assert gain - 0.02 <= ratio <= gain + 0.06  # zero-mean noise, slightly lifted by clipping at 0
        residual = v_dark - gain * v_norm
        # same unit noise field, scaled: std = li_noise_std - gain * normal std >= 0.7 li_noise_std here
        assert residual.std() >= 0.7 * dark.plan.conditions.li_noise_std


def _contrast_sum(none, other, box_mask):
    return float((none - other)[box_mask].sum())


def test_thermal_crossover_tiers_scale_ir_target_contrast_only():
    factors = {"easy": 0.6, "mid": 0.3, "hard": 0.1}
    runs = {"none": render(cfg_with(attributes={"tc_contrast": factors}), 3)}
    for i, tier in enumerate(factors):
        weights = [0.0, 0.0, 0.0]
        weights[i] = 1.0
        runs[tier] = render(
            cfg_with(attributes={"tc": 1.0, "tc_tier_weights": weights, "tc_contrast": factors}), 3
        )
        assert runs[tier].attributes["TC_tier"] == tier
    ir = {k: r.frames["infrared"][..., 0].astype(np.float64) for k, r in runs.items()}
    for tier in factors:  # RGB and labels untouched
        np.testing.assert_array_equal(runs[tier].frames["visible"], runs["none"].frames["visible"])
        np.testing.assert_array_equal(
            runs[tier].labels["infrared"].exist, runs["none"].labels["infrared"].exist
        )
    # the renders differ only by (1 - factor) * delta * heat at the target: ratios of the summed
    # differences are (1 - f_tier) / (1 - f_hard), whatever the target's heat map
    diff = {tier: ir["none"] - ir[tier] for tier in factors}
    assert (diff["hard"] >= -1).all()
    total = {tier: diff[tier].sum() for tier in factors}
    assert total["hard"] > 0
    for tier, f in factors.items():
        assert total[tier] / total["hard"] == pytest.approx((1 - f) / (1 - factors["hard"]), abs=0.03)
    # local contrast (box mean minus surrounding ring mean) falls with the tier
    lab = runs["none"].labels["infrared"]
    contrast = {k: [] for k in ir}
    for t in np.flatnonzero(lab.exist):
        x, y, w, h = lab.boxes[t].astype(int)
        for k, frames in ir.items():
            ring = frames[t, max(y - 3, 0) : y + h + 3, max(x - 3, 0) : x + w + 3]
            box = frames[t, y : y + h, x : x + w]
            contrast[k].append(box.mean() - (ring.sum() - box.sum()) / (ring.size - box.size))
    means = [np.mean(contrast[k]) for k in ("none", "easy", "mid", "hard")]
    assert means[0] > means[1] > means[2] > means[3]
    assert means[3] / means[0] < 0.3


def test_low_resolution_shrinks_the_target():
    big = {"size_px": [30.0, 48.0]}  # LR halves the span where the 6-px floor does not bind
    normal = render(cfg_with(target=big), 1)
    small = render(cfg_with(target=big, attributes={"lr": 1.0}), 1)
    assert small.attributes["LR"] and not normal.attributes["LR"]
    for m in ("visible", "infrared"):
        np.testing.assert_allclose(small.labels[m].span, 0.5 * normal.labels[m].span)
        w_small = np.median(small.labels[m].boxes[small.labels[m].exist, 2])
        w_norm = np.median(normal.labels[m].boxes[normal.labels[m].exist, 2])
        assert 0.35 <= w_small / w_norm <= 0.7


@pytest.mark.parametrize("index", [0, 1, 2, 3])
def test_boxes_match_the_rendered_sprite(index):
    """Two renders that differ only in the drone's gray level differ exactly on the target's pixels:
    their support must fill the labelled box (up to the faint anti-aliased rim)."""
    a = render(cfg_with(target={"dark_gray": [20.0, 20.0]}), index, "test")
    b = render(cfg_with(target={"dark_gray": [120.0, 120.0]}), index, "test")
    lab = a.labels["visible"]
    diff = np.abs(a.frames["visible"].astype(int) - b.frames["visible"].astype(int)).max(axis=-1)
    checked = 0
    for t in range(a.plan.n_frames):
        support = np.argwhere(diff[t] > 0)
        if not lab.exist[t]:
            continue
        x, y, w, h = lab.boxes[t].astype(int)
        (y0, x0), (y1, x1) = support.min(axis=0), support.max(axis=0)
        assert x0 <= x and y0 <= y and x1 >= x + w - 1 and y1 >= y + h - 1  # the box is all target
        assert x0 >= x - 2 and y0 >= y - 2 and x1 <= x + w + 1 and y1 <= y + h + 1  # and tight
        inner = diff[t, y : y + h, x : x + w]
        assert (inner > 0).mean() > 0.3
        checked += 1
    assert checked >= 8


def test_a_light_drone_is_brighter_than_its_sky_but_keeps_dark_motors():
    seq = render(cfg_with(target={"light_share": 1.0, "size_px": [30.0, 40.0]}, scene={"clouds": [0, 0]}), 2)
    labels, frames = seq.labels["visible"], seq.frames["visible"]
    t = int(np.flatnonzero(labels.exist)[0])
    x, y, w, h = (int(round(v)) for v in labels.boxes[t])
    patch = frames[t, y : y + h, x : x + w].astype(float).mean(axis=2)
    sky = np.median(frames[t, : max(y, 1)].astype(float).mean(axis=2))
    assert patch.max() > sky + 20  # the white shell
    assert patch.min() < sky - 40  # the dark motors
