"""The statistics of comparisons: known answers, the weighted AP against the metric, the corrections by
hand, and invariants of the bootstrap (hypothesis)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.errors import ConfigError
from uavfuse.evaluation.statistics import (
    PooledAP,
    Resampler,
    SeedFrames,
    SequenceRatio,
    StatsConfig,
    adjust,
    bootstrap_p_allowed,
    compare,
    describe,
    estimate,
    p_value,
    sequence_mean,
    verdict,
    weighted_ap,
)
from uavfuse.metrics import average_precision_from_iou

SEEDS = (0, 1, 2)
CONFIG = StatsConfig(replicates=2000)


def _acc(seed_seq: np.ndarray, name: str = ""):
    return sequence_mean(SEEDS[: seed_seq.shape[0]], seed_seq, name)


def _verdict_of(a: np.ndarray, b: np.ndarray, config: StatsConfig = CONFIG) -> str:
    return compare([[(1.0, _acc(a)), (-1.0, _acc(b))]], config).table["verdict"].iloc[0]


def test_identical_arms_are_equivalent():
    acc = np.random.default_rng(0).uniform(0.3, 0.9, (3, 30))
    family = compare([[(1.0, _acc(acc)), (-1.0, _acc(acc.copy()))]], CONFIG)
    row = family.table.iloc[0]
    assert (row["mean"], row["ci_lo"], row["ci_hi"], row["p"]) == (0.0, 0.0, 0.0, 1.0)
    assert row["verdict"] == "equivalent"


def test_one_frame_of_one_sequence_is_equivalent_not_better():
    rng = np.random.default_rng(1)
    b = rng.uniform(0.3, 0.9, (3, 30))
    a = b.copy()
    a[:, 4] += 1.0 / 300  # one frame of a 300-frame sequence gains IoU 1, in every seed
    assert _verdict_of(a, b) == "equivalent"


def test_small_difference_with_few_noisy_sequences_is_inconclusive():
    rng = np.random.default_rng(2)
    b = rng.uniform(0.0, 1.0, (3, 5))
    a = b + 0.005 + rng.normal(0.0, 0.15, (3, 5))
    assert _verdict_of(a, b) == "inconclusive"


def test_large_consistent_difference_is_better_and_its_mirror_worse():
    rng = np.random.default_rng(3)
    b = rng.uniform(0.3, 0.7, (3, 30))
    a = b + 0.1 + rng.normal(0.0, 0.01, (3, 30))
    assert _verdict_of(a, b) == "better"
    assert _verdict_of(b, a) == "worse"


def test_estimate_mean_is_the_mean_over_seeds_of_the_split_differences():
    rng = np.random.default_rng(4)
    a, b = rng.uniform(0, 1, (3, 12)), rng.uniform(0, 1, (3, 12))
    a[1, 3] = np.nan  # a sequence without frames in one seed is left out of that seed's mean
    est = estimate([(1.0, _acc(a)), (-1.0, _acc(b))], Resampler(CONFIG))
    expected = np.mean([np.nanmean(a[s]) - np.nanmean(b[s]) for s in range(3)])
    assert est.mean == pytest.approx(expected, abs=1e-15)
    assert est.ci_lo <= est.mean <= est.ci_hi
    assert (est.n_seeds, est.n_sequences) == (3, 12)


def test_a_replicate_is_the_mean_over_drawn_cells():
    rng = np.random.default_rng(5)
    d = rng.normal(0, 1, (3, 7))
    resampler = Resampler(StatsConfig(replicates=100))
    est = estimate([(1.0, _acc(d)), (-1.0, _acc(np.zeros_like(d)))], resampler)
    ws, wq = resampler.seeds(3), resampler.sequences(7)
    by_hand = np.einsum("bi,ij,bj->b", ws, d, wq) / (3 * 7)
    np.testing.assert_allclose(est.replicates, by_hand, rtol=1e-12)


def test_ratio_metric_recomputes_the_pooled_ratio():
    num = np.array([[1.0, 2.0, 0.0]])
    den = np.array([[2.0, 2.0, 0.0]])
    arm = SequenceRatio((0,), num, den)
    assert arm.observed()[0] == pytest.approx(3.0 / 4.0)
    counts = np.array([[2, 0, 1], [0, 0, 3]])
    np.testing.assert_allclose(arm.replicated(counts)[0], [2.0 / 4.0, np.nan])


def test_arms_must_list_the_same_seeds():
    with pytest.raises(ValueError, match="same seeds"):
        estimate(
            [(1.0, sequence_mean((0, 1), np.ones((2, 3)))), (-1.0, sequence_mean((0, 2), np.ones((2, 3))))],
            Resampler(CONFIG),
        )


def test_sequence_sets_are_drawn_independently_and_reproducibly():
    resampler = Resampler(CONFIG)
    a, b = resampler.sequences(20, "default"), resampler.sequences(20, "reappearance")
    assert a.shape == (2000, 20) and (a.sum(axis=1) == 20).all()
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(a, Resampler(CONFIG).sequences(20, "default"))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 5), st.floats(0, 1), st.booleans()), min_size=0, max_size=40),
    st.integers(1, 4),
)
def test_weighted_ap_with_unit_weights_is_the_metric(frames, extra_gt):
    sequence = np.array([f[0] for f in frames], dtype=int)
    score = np.round(np.array([f[1] for f in frames], dtype=float), 1)  # ties on purpose
    hit = np.array([f[2] for f in frames], dtype=bool)
    present = np.bincount(sequence[hit], minlength=6).astype(float)
    present[0] += extra_gt
    seed = SeedFrames(sequence, score, hit, present)
    expected = average_precision_from_iou(hit.astype(float), score, int(present.sum()), [0.5])[0]
    assert PooledAP((0,), (seed,)).observed()[0] == pytest.approx(expected, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 3), st.floats(0, 1), st.booleans()), min_size=1, max_size=25),
    st.lists(st.integers(0, 3), min_size=4, max_size=4),
)
def test_weighted_ap_equals_the_ap_of_the_duplicated_frames(frames, counts):
    sequence = np.array([f[0] for f in frames], dtype=int)
    score = np.round(np.array([f[1] for f in frames], dtype=float), 1)
    hit = np.array([f[2] for f in frames], dtype=bool)
    present = np.bincount(sequence[hit], minlength=4).astype(float) + 1
    counts = np.array(counts)
    order = np.argsort(-score, kind="stable")
    weights = counts[sequence[order]].astype(float)[None, :]
    got = weighted_ap(hit[order].astype(float), weights, np.array([counts @ present]))[0]
    dup = np.repeat(order, counts[sequence[order]])  # copies of a frame next to each other, in rank order
    n_gt = int(counts @ present)
    expected = average_precision_from_iou(hit[dup].astype(float), -np.arange(dup.size), n_gt, [0.5])[0]
    if n_gt == 0:
        assert np.isnan(got)
    else:
        assert got == pytest.approx(expected, abs=1e-12)


def test_holm_and_bh_by_hand():
    p = [0.01, 0.04, 0.03, np.nan, 0.5]
    np.testing.assert_allclose(adjust(p, "holm"), [0.04, 0.09, 0.09, np.nan, 0.5])
    np.testing.assert_allclose(adjust(p, "bh"), [0.04, 0.16 / 3, 0.16 / 3, np.nan, 0.5])
    assert np.isnan(adjust([np.nan], "holm")).all()
    with pytest.raises(ConfigError, match="correction"):
        adjust([0.1], "bonferroni")


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=30))
def test_adjusted_values_bound_the_raw_ones_and_keep_their_order(p):
    p = np.array(p)
    for correction in ("holm", "bh"):
        q = adjust(p, correction)
        assert (q >= p - 1e-15).all() and (q <= 1).all()
        order = np.argsort(p, kind="stable")
        assert (np.diff(q[order]) >= -1e-15).all()
    assert (adjust(p, "bh") <= adjust(p, "holm") + 1e-15).all()


def test_p_value_sources():
    resampler = Resampler(StatsConfig(replicates=999))
    zero = estimate([(1.0, _acc(np.zeros((3, 4)))), (-1.0, _acc(np.zeros((3, 4))))], resampler)
    shifted = estimate([(1.0, _acc(np.ones((3, 4)))), (-1.0, _acc(np.zeros((3, 4))))], resampler)
    assert p_value(zero, True) == 1.0 and p_value(zero, False) == 1.0
    assert p_value(shifted, True) == pytest.approx(2 / 1000) and p_value(shifted, False) == 0.0
    assert bootstrap_p_allowed(StatsConfig(replicates=4000), 10)
    assert not bootstrap_p_allowed(StatsConfig(replicates=4000), 11)


@pytest.mark.parametrize(
    ("lo", "hi", "q", "expected"),
    [
        (0.001, 0.02, 0.01, "better"),
        (-0.02, -0.001, 0.01, "worse"),
        (0.001, 0.02, 0.2, "inconclusive"),
        (-0.004, 0.009, 0.5, "equivalent"),
        (-0.01, 0.01, 0.5, "equivalent"),
        (-0.011, 0.004, 0.5, "inconclusive"),
        (0.001, 0.005, 0.01, "better"),
        (np.nan, np.nan, np.nan, "not measured"),
    ],
)
def test_verdict_rule(lo, hi, q, expected):
    assert verdict(lo, hi, q, StatsConfig()) == expected


@pytest.mark.parametrize(
    ("key", "value"), [("alpha", 0.0), ("margin", -0.1), ("replicates", 10), ("correction", "bonferroni")]
)
def test_bad_settings_name_the_key(key, value):
    with pytest.raises(ConfigError, match=f"stats.{key}"):
        StatsConfig(**{key: value})


def test_describe_states_effect_interval_and_verdict():
    row = {"mean": 0.004, "ci_lo": -0.006, "ci_hi": 0.013, "q": 0.41, "verdict": "inconclusive"}
    assert describe("DBF − ABF", row) == "DBF − ABF = +0.004 [-0.006, +0.013], inconclusive, q = 0.41"
    assert describe("x", {**row, "mean": np.nan, "verdict": "not measured"}) == "x: not measured"


def test_difference_of_differences_over_two_sequence_sets():
    rng = np.random.default_rng(6)
    gain_re = rng.normal(0.05, 0.01, (3, 10))
    gain_de = rng.normal(0.0, 0.01, (3, 14))
    terms = [
        (1.0, _acc(gain_re, "reappearance")),
        (-1.0, _acc(np.zeros((3, 10)), "reappearance")),
        (-1.0, _acc(gain_de, "default")),
        (1.0, _acc(np.zeros((3, 14)), "default")),
    ]
    family = compare([terms], CONFIG)
    assert family.table["verdict"].iloc[0] == "better"
    assert family.table["mean"].iloc[0] == pytest.approx(gain_re.mean() - gain_de.mean())


def test_an_arm_in_several_contrasts_is_resampled_once():
    calls = []

    class Counted:
        seeds, sequences, n_sequences = (0, 1, 2), "", 4

        def observed(self):
            return np.zeros(3)

        def replicated(self, counts):
            calls.append(counts.shape)
            return np.zeros((3, len(counts)))

    single = Counted()
    others = [_acc(np.full((3, 4), v)) for v in (0.1, 0.2, 0.3)]
    family = compare([[(1.0, arm), (-1.0, single)] for arm in others], CONFIG)
    assert len(calls) == 1 and family.m == 3
    np.testing.assert_allclose(family.table["mean"], [0.1, 0.2, 0.3])
