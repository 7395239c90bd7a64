"""EDL loss (three forms + KL) and the Gaussian box NLL."""

import math

import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.evidential import EDL_FORMS, dirichlet_kl_to_uniform, edl_loss, gaussian_nll

F64 = torch.float64

# Two samples: e = (3, 1) with target 0 -> alpha = (4, 2), S = 6; e = (0, 0) with target 1 -> alpha = (1, 1).
EVIDENCE = torch.tensor([[3.0, 1.0], [0.0, 0.0]], dtype=F64)
TARGET = torch.tensor([0, 1])
# Data terms by hand. log: log 6 - log 4 = log 1.5, and log 2. digamma: psi(6) - psi(4) = 1/4 + 1/5,
# and psi(2) - psi(1) = 1. mse: p = (2/3, 1/3) -> 2 * (1/3)^2 + 2 * (2/9) / 7 = 2/7; p = (1/2, 1/2) ->
# 2 * 1/4 + 2 * (1/4) / 3 = 2/3.
DATA = {"log": (math.log(1.5), math.log(2.0)), "digamma": (0.45, 1.0), "mse": (2 / 7, 2 / 3)}
# KL with alpha~ = (1, 2) (true-class evidence removed): lnG(3) - 2 lnG(2) - lnG(1) + (2 - 1)(psi(2) - psi(3))
# = ln 2 - 1/2; the second sample has alpha~ = (1, 1): KL = 0.
KL = (math.log(2.0) - 0.5, 0.0)


@pytest.mark.parametrize("form", EDL_FORMS)
def test_edl_hand_values(form):
    for kl_weight in (0.0, 0.5, 1.0):
        expected = sum(d + kl_weight * k for d, k in zip(DATA[form], KL, strict=True)) / 2
        loss = edl_loss(EVIDENCE, TARGET, kl_weight=kl_weight, form=form)
        assert loss.shape == () and loss.dtype == F64
        assert float(loss) == pytest.approx(expected, rel=1e-12)
    per_sample = edl_loss(EVIDENCE, TARGET, kl_weight=0.0, form=form, reduction="none")
    torch.testing.assert_close(per_sample, torch.tensor(DATA[form], dtype=F64))
    total = edl_loss(EVIDENCE, TARGET, kl_weight=0.0, form=form, reduction="sum")
    assert float(total) == pytest.approx(sum(DATA[form]), rel=1e-12)


def test_kl_hand_values_and_zero_at_uniform():
    torch.testing.assert_close(
        dirichlet_kl_to_uniform(torch.tensor([[1.0, 2.0], [1.0, 1.0]], dtype=F64)),
        torch.tensor(KL, dtype=F64),
    )
    assert torch.equal(dirichlet_kl_to_uniform(torch.ones(3, 4)), torch.zeros(3))
    # Evidence only on the true class -> alpha~ = 1 -> the KL term vanishes whatever its weight.
    evidence = torch.tensor([[5.0, 0.0], [0.0, 2.0]], dtype=F64)
    target = torch.tensor([0, 1])
    for form in EDL_FORMS:
        assert float(edl_loss(evidence, target, kl_weight=1.0, form=form)) == float(
            edl_loss(evidence, target, kl_weight=0.0, form=form)
        )


def test_kl_matches_torch_distributions():
    alpha = torch.tensor([[0.5, 2.0, 7.0], [1.0, 1.0, 30.0], [3.0, 3.0, 3.0]], dtype=F64)
    ours = dirichlet_kl_to_uniform(alpha)
    reference = torch.distributions.kl_divergence(
        torch.distributions.Dirichlet(alpha), torch.distributions.Dirichlet(torch.ones_like(alpha))
    )
    torch.testing.assert_close(ours, reference)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.0, 200.0), st.floats(0.0, 200.0)), min_size=3, max_size=3),
    st.sampled_from(EDL_FORMS),
    st.sampled_from([0.0, 0.5, 1.0]),
)
def test_more_true_evidence_lowers_the_loss(rows, form, kl_weight):
    evidence = torch.tensor(rows, dtype=F64, requires_grad=True)
    target = torch.tensor([0, 1, 0])
    loss = edl_loss(evidence, target, kl_weight=kl_weight, form=form, reduction="sum")
    (grad,) = torch.autograd.grad(loss, evidence)
    true_grad = grad.gather(1, target.unsqueeze(1)).squeeze(1)
    assert (true_grad < 0).all()
    bumped = evidence.detach().clone()
    bumped[torch.arange(3), target] += 1.0
    assert float(edl_loss(bumped, target, kl_weight=kl_weight, form=form, reduction="sum")) < loss.item()


@pytest.mark.parametrize("form", EDL_FORMS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_edl_finite_from_zero_to_huge_evidence(form, dtype):
    evidence = torch.tensor([[0.0, 0.0], [1e12, 0.0], [0.0, 1e12], [1e12, 1e12], [1e-8, 1e12]], dtype=dtype)
    evidence.requires_grad_(True)
    target = torch.tensor([0, 0, 0, 1, 1])
    loss = edl_loss(evidence, target, kl_weight=1.0, form=form, reduction="none")
    assert loss.dtype == dtype and torch.isfinite(loss).all()
    (grad,) = torch.autograd.grad(loss.sum(), evidence)
    assert torch.isfinite(grad).all()
    # Row 2: all evidence on the wrong class: alpha~ = (1, a), KL = ln a - 1 + 1/a with a = 1e12 + 1;
    # float64 lnG near 2.6e13 has an ulp of 0.004, hence the looser tolerance than at 1e6 below.
    kl = edl_loss(evidence, target, kl_weight=1.0, form=form, reduction="none") - edl_loss(
        evidence, target, kl_weight=0.0, form=form, reduction="none"
    )
    assert kl[2].item() == pytest.approx(math.log(1e12 + 1) - 1, rel=1e-3)
    wrong = torch.tensor([[0.0, 1e6]], dtype=dtype)
    kl_1e6 = dirichlet_kl_to_uniform(torch.tensor([[1.0, 1e6 + 1]], dtype=dtype))
    assert float(kl_1e6) == pytest.approx(
        math.log(1e6 + 1) - 1 + 1 / (1e6 + 1), rel=1e-9 if dtype == F64 else 1e-6
    )
    assert float(edl_loss(wrong, target[:1], kl_weight=1.0, form=form)) == pytest.approx(
        float(edl_loss(wrong, target[:1], kl_weight=0.0, form=form)) + float(kl_1e6), rel=1e-6
    )


def test_edl_gradcheck():
    evidence = (
        torch.rand(4, 3, dtype=F64, generator=torch.Generator().manual_seed(0)) * 4 + 0.2
    ).requires_grad_()
    target = torch.tensor([0, 2, 1, 0])
    for form in EDL_FORMS:
        assert torch.autograd.gradcheck(
            lambda e, f=form: edl_loss(e, target, kl_weight=0.7, form=f), (evidence,)
        )


def test_edl_dtypes_and_empty_batch():
    assert edl_loss(EVIDENCE.float(), TARGET, kl_weight=1.0).dtype == torch.float32
    half = edl_loss(EVIDENCE.bfloat16(), TARGET, kl_weight=1.0)
    assert half.dtype == torch.float32
    assert float(half) == pytest.approx(float(edl_loss(EVIDENCE, TARGET, kl_weight=1.0)), rel=1e-6)
    empty = torch.zeros(0, 2, requires_grad=True)
    loss = edl_loss(empty, torch.zeros(0, dtype=torch.long), kl_weight=1.0)
    assert loss.item() == 0.0 and loss.requires_grad


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"form": "ce"}, "unknown EDL loss form"),
        ({"reduction": "max"}, "unknown reduction"),
        ({"kl_weight": -0.1}, "kl_weight"),
        ({"kl_weight": float("nan")}, "kl_weight"),
        ({"target": torch.tensor([0, 2])}, r"\[0, 2\)"),
        ({"target": torch.tensor([0.0, 1.0])}, "integer class-index"),
        ({"target": torch.tensor([0, 1, 1])}, "integer class-index"),
        ({"evidence": torch.tensor([[1.0, -1.0], [0.0, 0.0]])}, ">= 0"),
        ({"evidence": torch.tensor([[1.0, float("inf")], [0.0, 0.0]])}, "finite"),
        ({"evidence": torch.tensor([1.0, 2.0])}, r"\[N, K\]"),
    ],
)
def test_edl_bad_input_raises(kwargs, message):
    args = {"evidence": EVIDENCE, "target": TARGET, "kl_weight": 1.0} | kwargs
    with pytest.raises(ValueError, match=message):
        edl_loss(**args)


# --- Gaussian NLL -----------------------------------------------------------------------------

# t = (1, 2, 3, 4), mu = (1, 1, 3, 2), log var = (0, 0, ln 2, -ln 2): per coordinate
# 0 + 0, 1/2 + 0, 0 + (ln 2)/2, 4/(2 * 0.5) - (ln 2)/2 -> total 4.5.
T = torch.tensor([[1.0, 2.0, 3.0, 4.0]], dtype=F64)
MU = torch.tensor([[1.0, 1.0, 3.0, 2.0]], dtype=F64)
LV = torch.tensor([[0.0, 0.0, math.log(2.0), -math.log(2.0)]], dtype=F64)


def test_gaussian_nll_hand_value():
    assert float(gaussian_nll(T, MU, LV)) == pytest.approx(4.5, rel=1e-14)
    assert gaussian_nll(T, MU, LV, reduction="none").shape == (1,)


def test_gaussian_nll_matches_torch_convention():
    gen = torch.Generator().manual_seed(3)
    target, mean = torch.randn(5, 3, 4, generator=gen), torch.randn(5, 3, 4, generator=gen)
    log_var = torch.rand(5, 3, 4, generator=gen) * 4 - 2
    reference = F.gaussian_nll_loss(mean, target, log_var.exp(), full=False, reduction="none")
    # torch: 0.5 (log var + diff^2 / var) per coordinate; ours sums the 4 coordinates per box.
    torch.testing.assert_close(gaussian_nll(target, mean, log_var, reduction="none"), reference.sum(-1))
    torch.testing.assert_close(
        gaussian_nll(target, mean, log_var, reduction="sum"), reference.sum(), rtol=1e-5, atol=1e-5
    )
    # torch's "mean" averages over coordinates too: ours = 4 x torch's mean.
    torch.testing.assert_close(
        gaussian_nll(target, mean, log_var),
        4 * F.gaussian_nll_loss(mean, target, log_var.exp(), reduction="mean"),
    )


def test_gaussian_nll_runs_in_fp32_under_low_precision():
    target, mean, log_var = (x.bfloat16() for x in (T, MU, LV))
    for args in ((target, mean, log_var), (T.half(), MU.half(), LV.half())):
        loss = gaussian_nll(*args)
        assert loss.dtype == torch.float32
        assert float(loss) == pytest.approx(float(gaussian_nll(*(a.float() for a in args))), rel=1e-7)
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        loss = gaussian_nll(T.float(), MU.float(), LV.float())
    assert loss.dtype == torch.float32 and float(loss) == pytest.approx(4.5, rel=1e-6)
    assert gaussian_nll(T, MU, LV).dtype == F64


def test_gaussian_nll_gradcheck_and_empty():
    gen = torch.Generator().manual_seed(4)
    inputs = tuple(torch.randn(3, 4, dtype=F64, generator=gen).requires_grad_() for _ in range(3))
    assert torch.autograd.gradcheck(gaussian_nll, inputs)
    empty = torch.zeros(0, 4, requires_grad=True)
    assert gaussian_nll(empty, empty, empty).item() == 0.0


@pytest.mark.parametrize(
    "args, kwargs, message",
    [
        ((T, MU, LV[:, :3]), {}, "shapes differ"),
        ((T.long(), MU, LV), {}, "floating"),
        ((T, MU, LV), {"reduction": "avg"}, "unknown reduction"),
    ],
)
def test_gaussian_nll_bad_input_raises(args, kwargs, message):
    with pytest.raises(ValueError, match=message):
        gaussian_nll(*args, **kwargs)
