"""Anchors: defaults, the reference fitness/BPR metric (hand-computed), k-means refit, order check."""

import warnings

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.detector.anchors import (
    anchor_fitness,
    check_anchor_order,
    default_anchors,
    fit_anchors,
)
from uavfuse.errors import ConfigError


def _clusters(centres, per_cluster=200, jitter=0.03, seed=0):
    rng = np.random.default_rng(seed)
    c = np.repeat(np.asarray(centres, dtype=float), per_cluster, axis=0)
    return c * (1.0 + jitter * rng.standard_normal(c.shape))


def _tiny_targets(n=2000, seed=0):
    """Drones 6–24 px (side of the equal-area square), aspect ratio 0.7–1.4."""
    rng = np.random.default_rng(seed)
    side, ar = rng.uniform(6, 24, n), rng.uniform(0.7, 1.4, n)
    return np.stack([side * np.sqrt(ar), side / np.sqrt(ar)], axis=1)


def test_default_anchors_are_the_reference_values():
    a = default_anchors()
    assert a.shape == (3, 3, 2)
    np.testing.assert_array_equal(a[0], [[10, 13], [16, 30], [33, 23]])
    np.testing.assert_array_equal(a[1], [[30, 61], [62, 45], [59, 119]])
    np.testing.assert_array_equal(a[2], [[116, 90], [156, 198], [373, 326]])
    np.testing.assert_array_equal(default_anchors((3, 4)), a[:2])
    np.testing.assert_array_equal(default_anchors((4, 5)), a[1:])
    with pytest.raises(ConfigError, match="levels"):
        default_anchors((2, 3))


def test_anchor_fitness_hand_computed():
    # box (10,10): vs (20,10) ratio min(0.5, 1) = 0.5, vs (10,10) ratio 1 → best 1, both anchors above 1/4.
    # box (1,10):  vs (20,10) 0.05, vs (10,10) 0.1 → best 0.1 < 1/4: unmatched.
    f = anchor_fitness(np.array([[20.0, 10.0], [10.0, 10.0]]), np.array([[10.0, 10.0], [1.0, 10.0]]))
    assert f.bpr == pytest.approx(0.5)
    assert f.aat == pytest.approx(1.0)
    assert f.fitness == pytest.approx(0.5)
    assert f.mean_best_ratio == pytest.approx(0.55)
    # thr = 1.5 → 1/thr = 0.667: box (10,10) still matches (10,10) only.
    f2 = anchor_fitness(
        np.array([[20.0, 10.0], [10.0, 10.0]]), np.array([[10.0, 10.0], [1.0, 10.0]]), thr=1.5
    )
    assert (f2.bpr, f2.aat, f2.fitness) == pytest.approx((0.5, 0.5, 0.5))
    # a torch tensor of per-level anchors [L, A, 2] is pooled the same way
    t = anchor_fitness(torch.tensor([[[20.0, 10.0]], [[10.0, 10.0]]]), np.array([[10.0, 10.0], [1.0, 10.0]]))
    assert t == f


def test_fit_anchors_recovers_known_clusters():
    centres = np.array([[5, 6], [9, 8], [12, 13], [18, 15], [22, 24], [30, 28]], dtype=float)
    wh = _clusters(centres)
    k = fit_anchors(wh, num_levels=2, per_level=3, seed=0)
    assert k.shape == (2, 3, 2)
    flat = k.reshape(-1, 2)
    assert np.all(np.diff(flat.prod(axis=1)) > 0), "sorted by area ascending"
    np.testing.assert_allclose(flat, centres, rtol=0.03)
    np.testing.assert_array_equal(fit_anchors(wh, 2, 3, seed=0), k)  # deterministic


def test_fit_anchors_drops_sub_min_size_boxes():
    wh = _clusters([[8, 8], [16, 16], [24, 24]], per_cluster=100)
    noisy = np.concatenate([wh, np.full((500, 2), 1.5)])
    np.testing.assert_array_equal(fit_anchors(noisy, 1, 3), fit_anchors(wh, 1, 3))


def test_refit_beats_default_anchors_on_tiny_targets():
    wh = _tiny_targets()
    refit = fit_anchors(wh, 2)
    default, fitted = anchor_fitness(default_anchors(), wh), anchor_fitness(refit, wh)
    # At the reference threshold 4 the default P3 anchors already match every 6–24 px box (BPR 1);
    # the refit wins on match quality and on the number of anchors matched per box.
    assert fitted.bpr >= default.bpr
    assert fitted.fitness > default.fitness + 0.1
    assert fitted.aat > default.aat + 1.0
    # At a stricter ratio threshold default anchors miss boxes; the refit recalls all.
    strict_default, strict_fitted = (anchor_fitness(a, wh, thr=2.0) for a in (default_anchors(), refit))
    assert strict_fitted.bpr == 1.0 > strict_default.bpr


def test_evolution_does_not_lower_fitness():
    wh = _tiny_targets(500)
    base = anchor_fitness(fit_anchors(wh, 2, seed=1), wh).fitness
    evolved = fit_anchors(wh, 2, seed=1, evolve=200)
    assert anchor_fitness(evolved, wh).fitness >= base
    assert np.all(np.diff(evolved.reshape(-1, 2).prod(axis=1)) >= 0)
    assert np.all(evolved >= 2.0)


@pytest.mark.parametrize(
    "wh, kw, match",
    [
        (np.zeros((0, 2)), {}, "non-empty array"),
        (np.ones((10, 3)), {}, "non-empty array"),
        (np.array([[1.0, -2.0]] * 10), {}, "finite and > 0"),
        (np.array([[np.nan, 2.0]] * 10), {}, "finite and > 0"),
        (np.full((4, 2), 10.0), {}, "at least 9 boxes"),
        (np.full((50, 2), 10.0), {}, "only 1 distinct"),
        (np.full((50, 2), 10.0), {"thr": 1.0}, "thr > 1"),
        (np.full((50, 2), 10.0), {"evolve": -1}, "evolve >= 0"),
    ],
)
def test_fit_anchors_rejects_bad_input(wh, kw, match):
    with pytest.raises(ConfigError, match=match):
        fit_anchors(wh, 3, **kw)


def test_anchor_fitness_rejects_bad_anchors():
    with pytest.raises(ConfigError, match="anchors"):
        anchor_fitness(np.array([[0.0, 1.0]]), np.ones((3, 2)))
    with pytest.raises(ConfigError, match="threshold"):
        anchor_fitness(np.ones((1, 2)), np.ones((3, 2)), thr=0.5)


@settings(max_examples=25, deadline=None)
@given(
    scale=st.floats(0.1, 10.0),
    seed=st.integers(0, 1000),
    thr=st.floats(1.5, 6.0),
)
def test_anchor_fitness_is_scale_invariant_and_bounded(scale, seed, thr):
    rng = np.random.default_rng(seed)
    wh, k = rng.uniform(2, 100, (40, 2)), rng.uniform(2, 100, (5, 2))
    f = anchor_fitness(k, wh, thr)
    g = anchor_fitness(k * scale, wh * scale, thr)
    np.testing.assert_allclose(tuple(f), tuple(g), rtol=1e-9, atol=1e-12)
    assert 0.0 <= f.bpr <= 1.0 and 0.0 <= f.aat <= 5.0
    assert 0.0 <= f.fitness <= f.mean_best_ratio <= 1.0


def test_check_anchor_order():
    strides = torch.tensor([8.0, 16.0, 32.0])
    a = torch.as_tensor(default_anchors(), dtype=torch.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_anchor_order(a, strides) is a
        same_area = torch.ones(3, 3, 2)
        assert check_anchor_order(same_area, strides) is same_area
    with pytest.warns(UserWarning, match="flipped"):
        flipped = check_anchor_order(a.flip(0), strides)
    torch.testing.assert_close(flipped, a)
