"""Opinion construction, validation, evidence mapping and helpers."""

import math

import pytest
import torch

from uavfuse.evidential import Opinion, mass_tolerance

F64 = torch.float64


def test_from_evidence_hand_values():
    # e = (3, 1): alpha = (4, 2), S = 6 -> b = (3/6, 1/6), u = 2/6, P = alpha / S = (4/6, 2/6).
    op = Opinion.from_evidence(torch.tensor([3.0, 1.0], dtype=F64))
    torch.testing.assert_close(op.belief, torch.tensor([0.5, 1 / 6], dtype=F64))
    torch.testing.assert_close(op.uncertainty, torch.tensor(1 / 3, dtype=F64))
    torch.testing.assert_close(op.projected(), torch.tensor([4 / 6, 2 / 6], dtype=F64))


def test_from_evidence_general_k_and_batch():
    # K = 3, e = (0, 2, 5): alpha = (1, 3, 6), S = 10 -> b = (0, .2, .5), u = .3.
    evidence = torch.tensor([[0.0, 2.0, 5.0], [0.0, 0.0, 0.0]]).expand(4, 2, 3)
    op = Opinion.from_evidence(evidence)
    assert op.batch_shape == (4, 2) and op.num_classes == 3 and op.dtype == torch.float32
    torch.testing.assert_close(op.belief[0, 0], torch.tensor([0.0, 0.2, 0.5]))
    torch.testing.assert_close(op.uncertainty[0, 0], torch.tensor(0.3))
    torch.testing.assert_close(op.uncertainty[:, 1], torch.ones(4))  # zero evidence is vacuous


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_from_evidence_extreme_range_stays_valid(dtype):
    evidence = torch.tensor([[0.0, 0.0], [1e12, 0.0], [1e12, 1e12], [1e-30, 3.0]], dtype=dtype)
    op = Opinion.from_evidence(evidence)
    assert torch.isfinite(op.belief).all() and torch.isfinite(op.uncertainty).all()
    Opinion(op.belief, op.uncertainty)  # passes validation
    assert float(op.uncertainty[1]) == pytest.approx(2 / (1e12 + 2), rel=1e-5)


@pytest.mark.parametrize(
    "evidence, message",
    [
        (torch.tensor([1.0, -0.5]), ">= 0"),
        (torch.tensor([1.0, float("nan")]), "NaN"),
        (torch.tensor([float("inf"), 1.0]), "NaN or inf"),
        (torch.tensor([1, 2]), "floating-point"),
    ],
)
def test_from_evidence_rejects_bad_input(evidence, message):
    with pytest.raises(ValueError, match=message):
        Opinion.from_evidence(evidence)


def test_vacuous_shapes_and_dtype():
    assert Opinion.vacuous().batch_shape == ()
    op = Opinion.vacuous(2, 3, num_classes=4, dtype=F64)
    assert op.belief.shape == (2, 3, 4) and op.uncertainty.shape == (2, 3) and op.dtype == F64
    assert Opinion.vacuous((2, 3)).batch_shape == (2, 3)
    assert torch.equal(op.belief, torch.zeros(2, 3, 4, dtype=F64))
    assert torch.equal(op.uncertainty, torch.ones(2, 3, dtype=F64))
    torch.testing.assert_close(op.projected(), torch.full((2, 3, 4), 0.25, dtype=F64))
    assert Opinion.vacuous(5).device == torch.device("cpu")


def test_valid_construction_and_tolerance_per_dtype():
    Opinion(torch.tensor([0.6, 0.2], dtype=F64), torch.tensor(0.2 + 5e-7, dtype=F64))
    with pytest.raises(ValueError, match="sum to 1"):
        Opinion(torch.tensor([0.6, 0.2], dtype=F64), torch.tensor(0.2 + 2e-6, dtype=F64))
    Opinion(torch.tensor([0.6, 0.2]), torch.tensor(0.2 + 5e-6))
    with pytest.raises(ValueError, match="sum to 1"):
        Opinion(torch.tensor([0.6, 0.2]), torch.tensor(0.2 + 5e-5))
    assert mass_tolerance(F64) == 1e-6 and mass_tolerance(torch.float32) == 1e-5


@pytest.mark.parametrize(
    "belief, uncertainty, message",
    [
        (torch.tensor([1.1, -0.1]), torch.tensor(0.0), "negative mass"),
        (torch.tensor([0.5, 0.6]), torch.tensor(-0.1), "negative mass"),
        (torch.tensor([0.5, 0.1]), torch.tensor(0.1), "sum to 1"),
        (torch.tensor([[0.5, 0.5]]), torch.tensor([0.0, 0.0]), "shape mismatch"),
        (torch.tensor([0.5, float("nan")]), torch.tensor(0.5), "NaN"),
        (torch.tensor([0.5, 0.5]), torch.tensor(float("inf")), "NaN"),
        (torch.tensor([1, 0]), torch.tensor(0), "floating-point"),
        (torch.tensor([0.5, 0.5]), torch.tensor(0.0, dtype=F64), "dtype"),
        ([0.5, 0.5], torch.tensor(0.0), "floating-point"),
        (torch.tensor(0.5), torch.tensor(0.5), r"\[\.\.\., K\]"),
    ],
)
def test_invalid_opinions_raise(belief, uncertainty, message):
    with pytest.raises(ValueError, match=message):
        Opinion(belief, uncertainty)


def test_indexing_and_to():
    op = Opinion.from_evidence(torch.arange(24.0).reshape(3, 4, 2))
    row = op[1]
    assert row.batch_shape == (4,) and torch.equal(row.belief, op.belief[1])
    picked = op[op.uncertainty < 0.2]
    assert picked.belief.shape == (int((op.uncertainty < 0.2).sum()), 2)
    assert op[..., 0].batch_shape == (3,)
    assert op[1:, 2].batch_shape == (2,)
    wide = op.to(F64)
    assert wide.dtype == F64 and wide.uncertainty.dtype == F64
    assert "batch_shape=(3, 4)" in repr(op)


def test_large_batch_is_vectorised():
    evidence = torch.rand(10**6, 2) * 50
    op = Opinion.from_evidence(evidence)
    Opinion(op.belief, op.uncertainty)
    assert op.batch_shape == (10**6,)
    assert math.isclose(float(op.projected().sum()), 10**6, rel_tol=1e-5)
