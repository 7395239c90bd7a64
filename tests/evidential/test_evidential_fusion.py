"""Fusion operators: hand-computed values, exact edge cases, properties, gradients."""

import math
from fractions import Fraction as F

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.evidential import Opinion, agreement, conflict, fuse
from uavfuse.names import BELIEF_FUSION

F64 = torch.float64


def op(b_uav, b_bg, u, dtype=F64):
    return Opinion(torch.tensor([b_uav, b_bg], dtype=dtype), torch.tensor(u, dtype=dtype))


def assert_opinion(result, belief, uncertainty, atol=1e-12):
    torch.testing.assert_close(result.belief, torch.tensor(belief, dtype=result.dtype), atol=atol, rtol=0)
    torch.testing.assert_close(
        result.uncertainty, torch.tensor(uncertainty, dtype=result.dtype), atol=atol, rtol=0
    )


def assert_same(x, y, atol=1e-12):
    torch.testing.assert_close(x.belief, y.belief, atol=atol, rtol=0)
    torch.testing.assert_close(x.uncertainty, y.uncertainty, atol=atol, rtol=0)


# Hand-computed references (exact fractions worked out on paper):
# A = (0.6, 0.2 | 0.2), B = (0.3, 0.3 | 0.4), D = (0.1, 0.7 | 0.2).
A = op(0.6, 0.2, 0.2)
B = op(0.3, 0.3, 0.4)
D = op(0.1, 0.7, 0.2)


def test_naive_hand_values():
    assert_opinion(fuse("naive", [A, B]), [0.45, 0.25], 0.3)
    assert_opinion(fuse("naive", [A, B, D]), [1.0 / 3, 0.4], 0.8 / 3)


def test_abf_hand_values():
    # b = (b1 u2 + b2 u1) / (u1 + u2) = (0.30, 0.14) / 0.6; u = 2 * 0.08 / 0.6.
    assert_opinion(fuse("abf", [A, B]), [0.5, 7 / 30], 4 / 15)
    # Three sources, product form: excl = (u2 u3, u1 u3, u1 u2) = (.08, .04, .08), sum .2;
    # b = (.6*.08 + .3*.04 + .1*.08, .2*.08 + .3*.04 + .7*.08) / .2 = (.34, .42); u = 3 * .016 / .2.
    assert_opinion(fuse("abf", [A, B, D]), [0.34, 0.42], 0.24)


def test_conflict_hand_value():
    # C = b1_uav b2_bg + b1_bg b2_uav = 0.6 * 0.3 + 0.2 * 0.3.
    torch.testing.assert_close(conflict(A, B), torch.tensor(0.24, dtype=F64))
    # K = 3: sum over j != k of a_j b_k = (sum a)(sum b) - sum_k a_k b_k = 0.9 * 0.6 - (0.06 + 0.03 + 0.08).
    a3 = Opinion(torch.tensor([0.2, 0.3, 0.4], dtype=F64), torch.tensor(0.1, dtype=F64))
    b3 = Opinion(torch.tensor([0.3, 0.1, 0.2], dtype=F64), torch.tensor(0.4, dtype=F64))
    torch.testing.assert_close(conflict(a3, b3), torch.tensor(0.37, dtype=F64))


def test_conflict_keeps_tiny_values():
    a = op(0.99, 1e-9, 0.01 - 1e-9, dtype=torch.float32)
    b = op(0.98, 2e-9, 0.02 - 2e-9, dtype=torch.float32)
    assert float(conflict(a, b)) == pytest.approx(0.99 * 2e-9 + 1e-9 * 0.98, rel=1e-5)


def abf_reference(opinions):
    """DESIGN's N-source ABF on (b_uav, b_bg, u) tuples of floats or Fractions (no dogmatic source):
    b = Σᵢ bᵢ Πⱼ≠ᵢ uⱼ / Σᵢ Πⱼ≠ᵢ uⱼ, u = N Πⱼ uⱼ / Σᵢ Πⱼ≠ᵢ uⱼ; written here apart from the package."""
    excl = [math.prod(o[2] for j, o in enumerate(opinions) if j != i) for i in range(len(opinions))]
    total = sum(excl)
    uav, bg = (sum(o[k] * e for o, e in zip(opinions, excl, strict=True)) / total for k in (0, 1))
    return uav, bg, len(opinions) * math.prod(o[2] for o in opinions) / total


def discounted(opinion, eta):
    """b' = η b, u' = 1 − η (b_uav + b_bg): DBF's ũ = 1 − Σ b̃, equal to DBF-doc's 1 − η + η u."""
    b_uav, b_bg, _ = opinion
    return eta * b_uav, eta * b_bg, 1 - eta * (b_uav + b_bg)


def as_tuple(opinion):
    return (*opinion.belief.tolist(), float(opinion.uncertainty))


def test_dbf_hand_values():
    # lam = 1: eta = 1 - C = 0.76; b~1 = (.456, .152), u~1 = .392; b~2 = (.228, .228), u~2 = .544;
    # ABF: b = (.33744, .172064) / .936, u = 2 * .392 * .544 / .936.
    assert_opinion(fuse("dbf", [A, B]), [703 / 1950, 5377 / 29250], 6664 / 14625)
    # lam = 2 and 0.5: eta = (1 - C^lam)^(1/lam) with C = .24 (irrational), then the discount and ABF
    # of abf_reference above, in plain floats: sqrt(1 - .24^2) and (1 - sqrt(.24))^2.
    for lam, eta in ((2.0, math.sqrt(1 - 0.24**2)), (0.5, (1 - math.sqrt(0.24)) ** 2)):
        a, b = (discounted(as_tuple(x), eta) for x in (A, B))
        uav, bg, u = abf_reference([a, b])
        assert_opinion(fuse("dbf", [A, B], lam=lam), [uav, bg], u)


def test_dbf_doc_hand_values():
    # P_A = (.7, .3), P_B = (.5, .5): PD = .2, CC = .8 * .6 = .48, DC = .096, agreement = .904.
    torch.testing.assert_close(agreement(A, B), torch.tensor(0.904, dtype=F64))
    # b'_A = (.5424, .1808), u'_A = .2768; b'_B = (.2712, .2712), u'_B = .4576; then ABF.
    assert_opinion(fuse("dbf_doc", [A, B]), [16837 / 38250, 123283 / 573750], 98956 / 286875)
    # lam = 2: agreement = sqrt(1 - .096^2) (irrational); with two views each eta_v is that agreement.
    eta = math.sqrt(1 - 0.096**2)
    torch.testing.assert_close(agreement(A, B, lam=2.0), torch.tensor(eta, dtype=F64))
    uav, bg, u = abf_reference([discounted(as_tuple(x), eta) for x in (A, B)])
    assert_opinion(fuse("dbf_doc", [A, B], lam=2.0), [uav, bg], u)


def test_dbf_doc_three_views_hand_values():
    # Pairwise agreements: A-B .904, A-D 1 - .5 * .64 = .68, B-D 1 - .3 * .48 = .856;
    # eta = (.904 * .68, .904 * .856, .68 * .856) = (.61472, .773824, .58208); then 3-source ABF, all
    # rational: computed exactly in Fractions by abf_reference.
    torch.testing.assert_close(agreement(A, D), torch.tensor(0.68, dtype=F64))
    torch.testing.assert_close(agreement(B, D), torch.tensor(0.856, dtype=F64))
    exact = [tuple(map(F, xs.split())) for xs in (".6 .2 .2", ".3 .3 .4", ".1 .7 .2")]  # A, B, D
    etas = (F(".904") * F(".68"), F(".904") * F(".856"), F(".68") * F(".856"))
    uav, bg, u = abf_reference([discounted(o, eta) for o, eta in zip(exact, etas, strict=True)])
    assert_opinion(fuse("dbf_doc", [A, B, D]), [float(uav), float(bg)], float(u))
    for order in ([B, D, A], [D, A, B], [A, D, B]):
        assert_same(fuse("dbf_doc", order), fuse("dbf_doc", [A, B, D]))


def test_single_view_is_identity_where_allowed():
    for method in ("naive", "abf", "dbf_doc"):
        assert_same(fuse(method, [A]), A, atol=0)


# --- exact edge cases -------------------------------------------------------------------------


def test_abf_dogmatic_cases():
    dog1, dog2 = op(0.7, 0.3, 0.0), op(0.2, 0.8, 0.0)
    assert_opinion(fuse("abf", [dog1, B]), [0.7, 0.3], 0.0, atol=0)
    assert_opinion(fuse("abf", [B, dog1]), [0.7, 0.3], 0.0, atol=0)
    assert_opinion(fuse("abf", [dog1, dog2]), [0.45, 0.55], 0.0, atol=1e-15)
    assert_opinion(fuse("abf", [dog1, B, dog2]), [0.45, 0.55], 0.0, atol=1e-15)
    assert_opinion(fuse("abf", [A, dog2, B]), [0.2, 0.8], 0.0, atol=0)
    assert_opinion(fuse("abf", [dog1, Opinion.vacuous(dtype=F64)]), [0.7, 0.3], 0.0, atol=0)


def test_abf_with_vacuous_views():
    # DESIGN's ABF with a vacuous view (b = 0, u = 1): b = b1 / (1 + u1), u = 2 u1 / (1 + u1): the
    # belief ratio is kept and u grows (a missed stream cannot veto, it only adds uncertainty).
    vac = Opinion.vacuous(dtype=F64)
    assert_opinion(fuse("abf", [A, vac]), [0.5, 1 / 6], 1 / 3)
    # Three views, two vacuous: b = b1 / (1 + 2 u1), u = 3 u1 / (1 + 2 u1).
    assert_opinion(fuse("abf", [vac, A, vac]), [0.6 / 1.4, 0.2 / 1.4], 0.6 / 1.4)
    assert_opinion(fuse("abf", [vac, vac]), [0.0, 0.0], 1.0, atol=0)


def test_dbf_total_conflict_is_vacuous():
    yes, no = op(1.0, 0.0, 0.0), op(0.0, 1.0, 0.0)
    for lam in (0.25, 1.0, 4.0):
        assert_opinion(fuse("dbf", [yes, no], lam=lam), [0.0, 0.0], 1.0, atol=0)
    # ABF on the same pair is confidently split instead (the failure mode DBF addresses).
    assert_opinion(fuse("abf", [yes, no]), [0.5, 0.5], 0.0, atol=0)
    assert_opinion(fuse("dbf_doc", [yes, no]), [0.0, 0.0], 1.0, atol=0)


@pytest.mark.parametrize("method", BELIEF_FUSION)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_no_nan_values_or_gradients_at_edge_cases(method, dtype):
    b1 = [[1.0, 0.0], [0.7, 0.3], [0.5, 0.0], [0.0, 0.0], [1.0, 0.0], [0.6, 0.2]]
    u1 = [0.0, 0.0, 0.5, 1.0, 0.0, 0.2]
    b2 = [[0.0, 1.0], [0.2, 0.8], [0.3, 0.0], [0.0, 0.0], [0.5, 0.0], [0.6, 0.2]]
    u2 = [0.0, 0.0, 0.7, 1.0, 0.5, 0.2]
    leaves = [torch.tensor(x, dtype=dtype, requires_grad=True) for x in (b1, u1, b2, u2)]
    views = [Opinion(leaves[0], leaves[1]), Opinion(leaves[2], leaves[3])]
    for lam in (0.5, 1.0, 2.0):
        fused = fuse(method, views, lam=lam)
        assert torch.isfinite(fused.belief).all() and torch.isfinite(fused.uncertainty).all()
        grads = torch.autograd.grad((fused.belief.sum() + 2 * fused.uncertainty).sum(), leaves)
        assert all(torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("method", BELIEF_FUSION)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_evidence_range_gives_finite_fusion_and_gradients(method, dtype):
    values = torch.tensor([0.0, 1e-6, 1.0, 1e3, 1e6, 1e9, 1e12], dtype=dtype)
    grid = torch.cartesian_prod(values, values, values, values)
    e1 = grid[:, :2].clone().requires_grad_(True)
    e2 = grid[:, 2:].clone().requires_grad_(True)
    fused = fuse(method, [Opinion.from_evidence(e1), Opinion.from_evidence(e2)])
    assert fused.dtype == dtype
    assert torch.isfinite(fused.belief).all() and torch.isfinite(fused.uncertainty).all()
    Opinion(fused.belief.detach(), fused.uncertainty.detach())
    grads = torch.autograd.grad(fused.belief[:, 0].sum() + fused.uncertainty.sum(), (e1, e2))
    assert all(torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("method", BELIEF_FUSION)
def test_gradcheck_interior(method):
    gen = torch.Generator().manual_seed(0)
    e1 = (torch.rand(3, 2, generator=gen, dtype=F64) * 5 + 0.1).requires_grad_(True)
    e2 = (torch.rand(3, 2, generator=gen, dtype=F64) * 5 + 0.1).requires_grad_(True)
    e3 = (torch.rand(3, 2, generator=gen, dtype=F64) * 5 + 0.1).requires_grad_(True)
    inputs = (e1, e2) if method == "dbf" else (e1, e2, e3)

    def fn(*evidence):
        fused = fuse(method, [Opinion.from_evidence(e) for e in evidence], lam=1.7)
        return fused.belief, fused.uncertainty

    assert torch.autograd.gradcheck(fn, inputs)


def test_batched_matches_elementwise_and_keeps_shape():
    gen = torch.Generator().manual_seed(1)
    e1, e2 = torch.rand(2, 3, 2, generator=gen) * 4, torch.rand(2, 3, 2, generator=gen) * 4
    e1[0, 0] = 0.0
    o1, o2 = Opinion.from_evidence(e1), Opinion.from_evidence(e2)
    for method in BELIEF_FUSION:
        fused = fuse(method, [o1, o2], lam=0.5)
        assert fused.batch_shape == (2, 3) and fused.dtype == torch.float32
        for i in range(2):
            for j in range(3):
                assert_same(fused[i, j], fuse(method, [o1[i, j], o2[i, j]], lam=0.5), atol=1e-6)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: fuse("mean", [A, B]), "unknown fusion method"),
        (lambda: fuse("dbf", [A, B, D]), "exactly two views"),
        (lambda: fuse("dbf", [A]), "exactly two views"),
        (lambda: fuse("abf", []), "at least one view"),
        (lambda: fuse("abf", A), "sequence of Opinion"),
        (lambda: fuse("abf", [A, (0.5, 0.5)]), "not an Opinion"),
        (lambda: fuse("abf", [A, Opinion.vacuous(3, dtype=F64)]), "batch shape"),
        (lambda: fuse("abf", [A, Opinion.vacuous()]), "float32"),
        (lambda: fuse("dbf", [A, B], lam=0.0), "lam"),
        (lambda: fuse("dbf_doc", [A, B], lam=float("inf")), "lam"),
        (lambda: agreement(A, B, lam=-1.0), "lam"),
        (lambda: conflict(A, Opinion.vacuous(num_classes=3, dtype=F64)), "K=3"),
    ],
)
def test_bad_calls_raise(call, message):
    with pytest.raises(ValueError, match=message):
        call()


# --- properties -------------------------------------------------------------------------------

mass = st.floats(0.0, 1.0, allow_nan=False)


@st.composite
def opinions(draw, size=4, positive_u=False):
    rows = draw(st.lists(st.tuples(mass, mass, mass), min_size=size, max_size=size))
    m = torch.tensor(rows, dtype=F64)
    if positive_u:
        m[:, 2] += 1e-3
    total = m.sum(dim=-1, keepdim=True)
    usable = total > 1e-6  # (near-)zero draws become vacuous opinions
    m = torch.where(usable, m / torch.where(usable, total, 1), torch.tensor([0.0, 0.0, 1.0], dtype=F64))
    return Opinion(m[:, :2], m[:, 2])


lams = st.sampled_from([0.25, 0.5, 1.0, 2.0, 4.0])


def assert_valid(result):
    assert (result.belief >= 0).all() and (result.uncertainty >= 0).all() and (result.uncertainty <= 1).all()
    assert ((result.belief.sum(-1) + result.uncertainty - 1).abs() <= 1e-12).all()


@settings(max_examples=60, deadline=None)
@given(opinions(), opinions(), lams)
def test_symmetry_and_validity(a, b, lam):
    for method in BELIEF_FUSION:
        ab, ba = fuse(method, [a, b], lam=lam), fuse(method, [b, a], lam=lam)
        assert_same(ab, ba, atol=1e-14)
        assert_valid(ab)


@settings(max_examples=40, deadline=None)
@given(opinions(), opinions(), opinions(), lams)
def test_three_view_validity_and_permutation(a, b, c, lam):
    for method in ("naive", "abf", "dbf_doc"):
        fused = fuse(method, [a, b, c], lam=lam)
        assert_valid(fused)
        assert_same(fused, fuse(method, [c, a, b], lam=lam), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(opinions())
def test_abf_idempotent_and_vacuous_rule(a):
    assert_same(fuse("abf", [a, a]), a, atol=1e-14)
    vac = Opinion.vacuous(4, dtype=F64)
    fused = fuse("abf", [a, vac])
    expected_u = torch.where(a.uncertainty > 0, 2 * a.uncertainty / (1 + a.uncertainty), 0)
    torch.testing.assert_close(fused.belief, a.belief / (1 + a.uncertainty.unsqueeze(-1)), atol=1e-14, rtol=0)
    torch.testing.assert_close(fused.uncertainty, expected_u, atol=1e-14, rtol=0)
    assert (fused.uncertainty >= a.uncertainty - 1e-15).all()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(mass, mass, mass, mass), min_size=4, max_size=4), lams)
def test_dbf_equals_abf_without_conflict(rows, lam):
    # Beliefs only on the UAV class in both views (or vacuous views): C = 0, eta = 1, DBF = ABF.
    r = torch.tensor(rows, dtype=F64)
    zeros = torch.zeros(4, dtype=F64)
    a = Opinion(torch.stack((r[:, 0], zeros), -1), 1 - r[:, 0])
    b = Opinion(torch.stack((r[:, 1], zeros), -1), 1 - r[:, 1])
    assert torch.equal(conflict(a, b), zeros)
    assert_same(fuse("dbf", [a, b], lam=lam), fuse("abf", [a, b]), atol=0)
    vac = Opinion.vacuous(4, dtype=F64)
    assert_same(fuse("dbf", [a, vac], lam=lam), fuse("abf", [a, vac]), atol=0)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1e-3))
def test_dbf_total_conflict_drives_u_to_one(eps):
    yes, no = op(1.0 - eps, 0.0, eps), op(0.0, 1.0 - eps, eps)
    fused = fuse("dbf", [yes, no], lam=1.0)
    # C = (1 - eps)^2, eta = 2 eps - eps^2, u~ = 1 - eta (1 - eps) >= 1 - 2 eps, fused u = u~.
    assert float(fused.uncertainty) >= 1 - 2 * eps - 1e-15
    assert float(fuse("abf", [yes, no]).uncertainty) == pytest.approx(eps, abs=1e-15)


@settings(max_examples=50, deadline=None)
@given(opinions(positive_u=True), opinions(positive_u=True))
def test_lambda_limits_and_monotonicity(a, b):
    abf = fuse("abf", [a, b])
    u_by_lam = [fuse("dbf", [a, b], lam=lam).uncertainty for lam in (0.25, 0.5, 1.0, 2.0, 4.0, 64.0)]
    for lower, higher in zip(u_by_lam, u_by_lam[1:], strict=False):
        assert (higher <= lower + 1e-12).all()  # eta grows with lam, so discounting weakens
    assert (u_by_lam[-1] >= abf.uncertainty - 1e-12).all()  # discounting only adds uncertainty
    # lam -> infinity: eta -> 1 for C < 1 (here u >= 3e-4 keeps C and DC below 1 - 3e-4).
    assert_same(fuse("dbf", [a, b], lam=1e5), abf, atol=1e-12)
    assert_same(fuse("dbf_doc", [a, b], lam=1e5), abf, atol=1e-12)


def test_lambda_to_zero_discounts_everything():
    fused = fuse("dbf", [A, B], lam=1e-3)  # eta = (1 - 0.24^0.001)^1000 ~ 1e-2850
    assert float(fused.uncertainty) == pytest.approx(1.0, abs=1e-12)
    assert float(fused.belief.sum()) == pytest.approx(0.0, abs=1e-12)


@st.composite
def same_projection_pairs(draw):
    """Two opinions with exactly equal projected probability (dyadic masses, so PD is exactly 0)."""
    rows = []
    for _ in range(4):
        n_uav = draw(st.integers(0, 64))
        n_bg = draw(st.integers(0, 64 - n_uav))
        n_u = 64 - n_uav - n_bg
        shift = draw(st.integers(0, n_u // 2))  # move 2 * shift of u into the beliefs, shift each
        rows.append((n_uav, n_bg, n_u, n_uav + shift, n_bg + shift, n_u - 2 * shift))
    m = torch.tensor(rows, dtype=F64) / 64
    return Opinion(m[:, :2], m[:, 2]), Opinion(m[:, 3:5], m[:, 5])


@settings(max_examples=60, deadline=None)
@given(same_projection_pairs(), lams)
def test_dbf_doc_agreement_is_one_when_projected_distance_is_zero(pair, lam):
    a, b = pair
    assert torch.equal(a.projected(), b.projected())
    assert torch.equal(agreement(a, b, lam=lam), torch.ones(4, dtype=F64))
    assert_same(fuse("dbf_doc", [a, b], lam=lam), fuse("abf", [a, b]), atol=0)
