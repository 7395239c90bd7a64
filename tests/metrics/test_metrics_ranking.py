"""AUROC, AURC, sparsification/AUSE and Spearman ρ: hand values, ties, limits, sklearn/scipy."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import stats

from uavfuse.metrics import aurc, auroc, sparsification, spearman_rho


def test_auroc_hand_values():
    assert auroc([0.1, 0.4, 0.35, 0.8], [0, 0, 1, 1]) == 0.75
    # pairs (pos, neg): (.5,.5) tie 1/2, (.5,.2) 1, (.9,.5) 1, (.9,.2) 1 → 3.5 / 4
    assert auroc([0.5, 0.5, 0.2, 0.9], [1, 0, 0, 1]) == 0.875
    assert auroc([1, 2, 3], [0, 1, 1]) == 1.0 and auroc([3, 2, 1], [0, 1, 1]) == 0.0
    assert auroc([7, 7, 7, 7], [0, 1, 0, 1]) == 0.5


def test_auroc_one_class_is_nan():
    assert math.isnan(auroc([0.1, 0.2], [1, 1]))
    assert math.isnan(auroc([0.1, 0.2], [False, False]))
    assert math.isnan(auroc([], []))


@pytest.mark.parametrize("seed", [0, 1])
def test_auroc_against_sklearn(seed):
    from sklearn.metrics import roc_auc_score

    rng = np.random.default_rng(seed)
    y = rng.random(2000) < 0.3
    s = np.round(rng.normal(y * 0.7, 1.0), 1)  # rounded: many ties
    assert auroc(s, y) == pytest.approx(roc_auc_score(y, s), abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, 12, elements=st.floats(-5, 5)), arrays(np.bool_, 12))
def test_auroc_bruteforce_and_symmetry(s, y):
    pos, neg = s[y], s[~y]
    if len(pos) == 0 or len(neg) == 0:
        assert math.isnan(auroc(s, y))
        return
    pairs = [(p > q) + 0.5 * (p == q) for p in pos for q in neg]
    assert auroc(s, y) == pytest.approx(np.mean(pairs), abs=1e-12)
    assert auroc(-s, y) == pytest.approx(1 - auroc(s, y), abs=1e-12)


def test_sparsification_hand_values():
    r = sparsification([0.1, 0.5, 0.2, 0.9], [0.2, 0.1, 0.4, 0.3], n_steps=4)
    np.testing.assert_allclose(r.fractions, [0, 0.25, 0.5, 0.75, 1])
    # remove most uncertain first: errors by uncertainty .2, .9, .1, .5; last point keeps one sample
    np.testing.assert_allclose(r.curve, [0.425, 0.5, 0.3, 0.5, 0.5], atol=1e-15)
    np.testing.assert_allclose(r.oracle, [0.425, 0.8 / 3, 0.15, 0.1, 0.1], atol=1e-15)
    # 0.25 · Σ trapezoids of (0, .2333, .15, .4, .4)
    assert r.ause == pytest.approx(0.25 * (0.7 / 6 + (0.7 / 3 + 0.15) / 2 + 0.275 + 0.4), abs=1e-14)
    assert r.ause == pytest.approx(0.24583333333333335, abs=1e-14)


def test_sparsification_ties_and_limits():
    e = np.array([0.1, 0.5, 0.2, 0.9])
    flat = sparsification(e, np.ones(4), n_steps=4)  # all tied: expected remaining mean is the mean
    np.testing.assert_allclose(flat.curve, 0.425, atol=1e-15)
    perfect = sparsification(e, e, n_steps=4)  # uncertainty ranks like the error → equals the oracle
    assert perfect.ause == pytest.approx(0.0, abs=1e-15)
    one = sparsification([0.3], [1.0])
    assert one.ause == 0.0 and np.all(one.curve == 0.3)
    empty = sparsification([], [])
    assert math.isnan(empty.ause) and empty.curve.shape == (101,)
    # ties resolved in expectation: input order does not matter
    rng = np.random.default_rng(0)
    err, unc = rng.random(200), rng.integers(0, 5, 200).astype(float)
    perm = rng.permutation(200)
    a, b = sparsification(err, unc, n_steps=7), sparsification(err[perm], unc[perm], n_steps=7)
    np.testing.assert_allclose(a.curve, b.curve, atol=1e-12)


def test_sparsification_tie_block_is_average_over_orders():
    # two tied most-uncertain samples (errors .8 and .2), then .5: removing one of the tied pair leaves
    # {.2, .5} or {.8, .5} with equal chance → expected remaining mean (.35 + .65) / 2 = .5
    r = sparsification([0.8, 0.2, 0.5], [1.0, 1.0, 0.0], n_steps=3)
    assert r.curve[1] == pytest.approx(0.5, abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(
    arrays(np.float64, 15, elements=st.floats(0, 1)),
    arrays(np.float64, 15, elements=st.floats(0, 10)),
    st.integers(1, 20),
)
def test_sparsification_curve_dominates_oracle(e, u, n_steps):
    r = sparsification(e, u, n_steps=n_steps)
    assert np.all(r.curve >= r.oracle - 1e-12) and r.ause >= -1e-12
    assert r.curve[0] == pytest.approx(e.mean(), abs=1e-12) == r.oracle[0]


def test_spearman_hand_value_and_scipy():
    # ranks y = (1, 2, 3.5, 5, 3.5): cov 8, var 10 and 9.5
    assert spearman_rho([1, 2, 3, 4, 5], [5, 6, 7, 8, 7]) == pytest.approx(8 / math.sqrt(95), abs=1e-15)
    rng = np.random.default_rng(0)
    x, y = rng.random(300), np.round(rng.random(300), 1)
    assert spearman_rho(x, y) == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-14)
    assert spearman_rho([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)


def test_spearman_constant_or_short_is_nan():
    assert math.isnan(spearman_rho([1, 1, 1], [1, 2, 3]))
    assert math.isnan(spearman_rho([1, 2, 3], [0.5, 0.5, 0.5]))
    assert math.isnan(spearman_rho([1.0], [2.0]))
    with pytest.raises(ValueError, match="non-finite"):
        spearman_rho([1, np.nan], [1, 2])


def test_aurc_hand_values_and_limits():
    # most certain first: F, ok, ok → risks 1/1, 1/2, 1/3
    assert aurc([0.1, 0.2, 0.3], [True, False, False]) == pytest.approx((1 + 1 / 2 + 1 / 3) / 3)
    # the reversed ranking puts the failure last: 0, 0, 1/3
    assert aurc([0.3, 0.2, 0.1], [True, False, False]) == pytest.approx((1 / 3) / 3)
    assert aurc([0.5, 0.5, 0.5, 0.5], [True, False, True, False]) == pytest.approx(0.5)  # all tied: the rate
    assert aurc([0.1, 0.2], [False, False]) == 0.0 and aurc([0.1, 0.2], [True, True]) == 1.0
    assert math.isnan(aurc([], []))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.booleans()), min_size=1, max_size=12))
def test_aurc_with_ties_is_the_mean_over_tie_orders(frames):
    u = np.array([f[0] for f in frames], dtype=float)
    fail = np.array([f[1] for f in frames])
    # every order of the tied frames, most certain first, averaged (small N: all orders of each group)
    groups = [np.flatnonzero(u == v) for v in np.unique(u)]
    if np.prod([math.factorial(len(g)) for g in groups]) > 5000:
        return
    values = []
    for perms in itertools.product(*(itertools.permutations(g) for g in groups)):
        order = np.concatenate([np.array(p, dtype=int) for p in perms])
        k = np.arange(1, len(order) + 1)
        values.append(np.mean(np.cumsum(fail[order]) / k))
    assert aurc(u, fail) == pytest.approx(np.mean(values), abs=1e-12)
