"""Stratified per-sequence conditions: exact counts per split, uniform marginals, test-split coverage."""

import math

import numpy as np
import pytest

from uavfuse.data.synth.config import SynthConfig
from uavfuse.data.synth.sequence import STRATIFIED, generate_sequence, plan_sequence, stratified_uniform

ATTRIBUTES = ("TC", "FM", "SV", "LI", "LR", "OV", "OC")


@pytest.mark.parametrize("size", [1, 7, 30])
def test_stratified_uniforms_fill_every_stratum_once_per_block(size):
    cfg = SynthConfig()
    cfg.splits.test = size
    for decision in STRATIFIED:
        for block in range(2):
            rng = np.random.default_rng(block)
            us = [
                stratified_uniform(cfg, "test", block * size + i, decision, float(rng.random()))
                for i in range(size)
            ]
            assert all(0.0 <= u < 1.0 for u in us)
            assert sorted(math.floor(u * size) for u in us) == list(range(size))


def test_a_share_gives_floor_or_ceil_sequences_per_split():
    cfg = SynthConfig()
    cfg.splits.test = 30
    plans = [plan_sequence(cfg, "test", i) for i in range(30)]
    a, p = cfg.attributes, cfg.presence
    counts = {
        "tc": sum(plan.conditions.tc_tier is not None for plan in plans),
        "li": sum(plan.conditions.li for plan in plans),
        "lr": sum(plan.conditions.lr for plan in plans),
        "fm": sum(plan.conditions.fm for plan in plans),
        "sv": sum(plan.conditions.sv for plan in plans),
        "ov": sum(plan.request.absence == "ov" for plan in plans),
        "oc": sum(plan.request.absence == "oc" for plan in plans),
    }
    shares = {"tc": a.tc, "li": a.li, "lr": a.lr, "fm": a.fm, "sv": a.sv, "ov": p.ov_share, "oc": p.oc_share}
    for name, share in shares.items():
        assert math.floor(share * 30 - 1e-9) <= counts[name] <= math.ceil(share * 30 + 1e-9), name


def test_default_test_split_covers_every_attribute_in_five_sequences():
    """The CPU demo's Table 6 rests on at least 5 test sequences per attribute (measured on the labels)."""
    cfg = SynthConfig()
    assert cfg.splits.test >= 24
    rows = [generate_sequence(cfg, "test", i, render=False).attributes for i in range(cfg.splits.test)]
    for name in ATTRIBUTES:
        assert sum(bool(row[name]) for row in rows) >= 5, name
