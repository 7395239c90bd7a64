"""Per-frame corruptions: identity at severity 0, determinism per (seed, sequence, frame), and each
model's physics growing with severity (contrast, brightness, noise, sharpness, target contrast)."""

import numpy as np
import pytest

from uavfuse.degrade import CORRUPTIONS, SEVERITIES, corrupt
from uavfuse.errors import ConfigError

BOX = [60.0, 40.0, 16.0, 12.0]  # the target, x y w h


def scene(gray: bool) -> np.ndarray:
    """A 96x128 textured frame with a bright 16x12 target at BOX (thermal: three equal channels)."""
    rng = np.random.default_rng(7)
    yy, xx = np.mgrid[0:96, 0:128]
    base = 90 + 40 * np.sin(xx / 9.0) * np.cos(yy / 13.0) + rng.normal(0, 3, (96, 128))
    base[40:52, 60:76] = 220
    img = np.repeat(base[..., None], 3, axis=2)
    if not gray:
        img[..., 0] += 20
        img[..., 2] -= 20
    return np.clip(img, 0, 255).astype(np.uint8)


def run(modality, name, severity, frame=0, box=BOX, seed=0):
    img = scene(modality == "infrared")
    return img, corrupt(img, modality, name, severity, seed=seed, sequence="seq_a", frame=frame, box=box)


def at_every_severity(modality, name, measure, **kwargs):
    return [measure(run(modality, name, s, **kwargs)[1].astype(float)) for s in SEVERITIES]


def strictly_decreasing(values):
    return all(a > b for a, b in zip(values, values[1:], strict=False))


@pytest.mark.parametrize(("modality", "name"), sorted(CORRUPTIONS))
def test_severity_zero_is_the_clean_frame_and_the_others_are_deterministic(modality, name):
    img, out = run(modality, name, 0)
    assert out is img  # bit for bit: the very array
    for severity in SEVERITIES[1:]:
        _, a = run(modality, name, severity, frame=3)
        _, b = run(modality, name, severity, frame=3)
        assert a.dtype == np.uint8 and a.shape == img.shape
        np.testing.assert_array_equal(a, b)  # same (seed, sequence, frame): same frame
        assert not np.array_equal(a, img)
    assert len(CORRUPTIONS[(modality, name)].levels) == len(SEVERITIES)


def test_random_corruptions_differ_per_frame_and_seed():
    _, first = run("visible", "noise", 2, frame=0)
    _, second = run("visible", "noise", 2, frame=1)
    _, other_seed = run("visible", "noise", 2, frame=0, seed=1)
    assert not np.array_equal(first, second) and not np.array_equal(first, other_seed)


def test_haze_pulls_contrast_toward_the_airlight():
    contrast = at_every_severity("visible", "haze", lambda x: x.std())
    assert strictly_decreasing(contrast)
    means = at_every_severity("visible", "haze", lambda x: x.mean())
    assert means[-1] > means[0]  # toward the bright airlight (0.85 * 255)
    _, strongest = run("visible", "haze", 4)
    img = scene(False).astype(float)
    np.testing.assert_allclose(strongest, img * 0.2 + 0.85 * 255 * 0.8, atol=0.51)  # Koschmieder, t = 0.2


def test_low_light_darkens_and_adds_shot_noise():
    brightness = at_every_severity("visible", "low_light", lambda x: x.mean())
    assert strictly_decreasing(brightness)
    img, dark = run("visible", "low_light", 4)
    expected = 255 * (0.1 * (img / 255.0) ** 2.2) ** (1 / 2.2)  # the noiseless darkened frame
    residual = dark - expected
    assert abs(residual.mean()) < 2.0 and residual.std() > 3.0  # unbiased, grainy


def test_noise_adds_the_stated_sigma():
    for modality, name in (("visible", "noise"), ("infrared", "noise")):
        img, out = run(modality, name, 2)
        sigma = CORRUPTIONS[(modality, name)].levels[2]
        residual = out.astype(float) - img
        expected = sigma if modality == "visible" else sigma * np.sqrt(1 + 0.6**2)
        assert residual.std() == pytest.approx(expected, rel=0.15)


def test_thermal_stripes_are_a_fixed_pattern_and_channels_stay_equal():
    img, a = run("infrared", "noise", 3, frame=0)
    _, b = run("infrared", "noise", 3, frame=5)
    assert (a[..., 0] == a[..., 1]).all() and (a[..., 1] == a[..., 2]).all()
    column_offsets = lambda x: (x.astype(float) - img)[..., 0].mean(axis=0)  # noqa: E731
    # the column pattern repeats from frame to frame, the temporal noise does not
    assert np.corrcoef(column_offsets(a), column_offsets(b))[0, 1] > 0.8
    assert not np.array_equal(a, b)


def test_blurs_remove_fine_detail_with_severity():
    sharpness = lambda x: np.abs(np.diff(x, axis=1)).mean()  # noqa: E731
    assert strictly_decreasing(at_every_severity("infrared", "blur", sharpness))
    assert strictly_decreasing(at_every_severity("visible", "motion_blur", sharpness))


def test_occlusion_covers_the_stated_area():
    img = scene(False)
    for severity in SEVERITIES[1:]:
        _, out = run("visible", "occlusion", severity)
        covered = (out != img).any(axis=2).mean()
        area = CORRUPTIONS[("visible", "occlusion")].levels[severity]
        assert area <= covered < area + 0.1


def target_contrast(x):
    return x[40:52, 60:76, 0].mean() - x[20:32, 20:40, 0].mean()


def test_crossover_pulls_the_target_toward_its_background_and_nothing_else():
    contrast = at_every_severity("infrared", "crossover", target_contrast)
    assert strictly_decreasing(contrast)
    assert contrast[-1] < 0.2 * contrast[0]
    img, out = run("infrared", "crossover", 4)
    outside = np.ones(img.shape[:2], bool)
    outside[40:52, 60:76] = False
    np.testing.assert_array_equal(out[outside], img[outside])
    _, absent = run("infrared", "crossover", 4, box=None)
    np.testing.assert_array_equal(absent, scene(True))  # no target, nothing to pull


def test_decoys_are_warm_blobs_away_from_the_target():
    img = scene(True)
    for severity in SEVERITIES[1:]:
        _, out = run("infrared", "decoys", severity)
        np.testing.assert_array_equal(out[36:56, 56:80], img[36:56, 56:80])  # the target untouched
        warm = (out[..., 0].astype(int) - img[..., 0]) > 60
        assert warm.any()
    counts = [int(c) for c in CORRUPTIONS[("infrared", "decoys")].levels]
    assert counts == [0, 1, 2, 4, 6]


def full_frame_decoys(img, count, rng, box):
    """The decoy model computed over every pixel (the definition; the corruption computes each blob's
    square only)."""
    height, width = img.shape[:2]
    if box is None:
        size, peak = 8.0, float(img.max())
    else:
        size = max(4.0, float(np.mean(box[2:])))
        peak = float(
            img[
                int(box[1]) : int(np.ceil(box[1] + box[3])), int(box[0]) : int(np.ceil(box[0] + box[2]))
            ].max()
        )
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    out, placed, tries = img.copy(), 0, 0
    while placed < count and tries < 100:
        tries += 1
        cx, cy = rng.uniform(size, width - size), rng.uniform(size, height - size)
        if box is not None:
            x, y, w, h = box
            if x - 2 * size <= cx <= x + w + 2 * size and y - 2 * size <= cy <= y + h + 2 * size:
                continue
        d2 = (xx - cx) ** 2 + (yy - cy) ** 2
        blob = np.where(d2 <= size**2, np.exp(-d2 / (2 * (size / 3) ** 2)), 0.0)[..., None]
        out = np.maximum(out, out + (peak - out) * blob)
        placed += 1
    return out


@pytest.mark.parametrize("box", [BOX, None, [2.0, 3.0, 5.0, 4.0]])
def test_decoys_computed_per_blob_square_are_the_full_frame_model_bit_for_bit(box):
    model = CORRUPTIONS[("infrared", "decoys")].model
    img = scene(True).astype(np.float32)
    for seed in range(20):
        got = model(img, 6, np.random.default_rng(seed), box, None)
        want = full_frame_decoys(img, 6, np.random.default_rng(seed), box)
        np.testing.assert_array_equal(got, want)


def test_bad_names_severities_and_images_are_named():
    img = scene(False)
    with pytest.raises(ConfigError, match="unknown visible corruption 'crossover'"):
        corrupt(img, "visible", "crossover", 1, seed=0, sequence="s", frame=0)
    with pytest.raises(ConfigError, match="severity"):
        corrupt(img, "visible", "haze", 5, seed=0, sequence="s", frame=0)
    with pytest.raises(ConfigError, match="modality"):
        corrupt(img, "radar", "haze", 1, seed=0, sequence="s", frame=0)
    with pytest.raises(ValueError, match="uint8"):
        corrupt(img.astype(float), "visible", "haze", 1, seed=0, sequence="s", frame=0)
