"""Gate MLP and gated fusion, objectness encoding, KL annealing schedule."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.evidential import GateMLP, Opinion, gated_fusion, kl_annealing_weight, objectness_encoding

F64 = torch.float64


def test_gate_parameter_count_and_output():
    gate = GateMLP()
    # Linear(4, 16): 4 * 16 + 16 = 80; Linear(16, 1): 16 + 1 = 17.
    assert sum(p.numel() for p in gate.parameters()) == 97
    b_rgb, b_ir = torch.rand(5, 3, 2) / 2, torch.rand(5, 3, 2) / 2
    g = gate(b_rgb, b_ir)
    assert g.shape == (5, 3) and ((g > 0) & (g < 1)).all()
    expected = torch.sigmoid(gate.net(torch.cat((b_rgb, b_ir), dim=-1))).squeeze(-1)
    torch.testing.assert_close(g, expected)
    g.sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in gate.parameters())


def test_gate_input_order_is_rgb_then_ir():
    gate = GateMLP()
    with torch.no_grad():
        for p in gate.parameters():
            p.zero_()
        gate.net[0].weight[0, 0] = 1.0  # hidden unit 0 reads b_rgb(uav) only
        gate.net[2].weight[0, 0] = 10.0
    rgb_uav = gate(torch.tensor([[0.5, 0.0]]), torch.tensor([[0.0, 0.0]]))
    ir_uav = gate(torch.tensor([[0.0, 0.0]]), torch.tensor([[0.5, 0.0]]))
    torch.testing.assert_close(rgb_uav, torch.sigmoid(torch.tensor([5.0])))
    torch.testing.assert_close(ir_uav, torch.tensor([0.5]))


def test_gate_rejects_bad_shapes():
    with pytest.raises(ValueError, match="equal shape"):
        GateMLP()(torch.rand(3, 2), torch.rand(3, 3))
    with pytest.raises(ValueError, match="hidden"):
        GateMLP(hidden=0)


def test_gated_fusion_hand_values():
    # g = 0.25: b = 0.25 (0.8, 0.1) + 0.75 (0.2, 0.4) = (0.35, 0.325), u = 1 - 0.675.
    g = torch.tensor([0.25, 1.0, 0.0], dtype=F64)
    b_rgb = torch.tensor([[0.8, 0.1], [0.8, 0.1], [0.8, 0.1]], dtype=F64)
    b_ir = torch.tensor([[0.2, 0.4], [0.2, 0.4], [0.2, 0.4]], dtype=F64)
    fused = gated_fusion(g, b_rgb, b_ir)
    torch.testing.assert_close(fused.belief, torch.tensor([[0.35, 0.325], [0.8, 0.1], [0.2, 0.4]], dtype=F64))
    torch.testing.assert_close(fused.uncertainty, torch.tensor([0.325, 0.1, 0.4], dtype=F64))
    with pytest.raises(ValueError, match="matching shapes"):
        gated_fusion(g[:2], b_rgb, b_ir)


@settings(max_examples=50, deadline=None)
@given(st.floats(0, 1), st.lists(st.floats(0, 50), min_size=4, max_size=4))
def test_gated_fusion_is_a_valid_opinion(g, evidence):
    e = torch.tensor(evidence, dtype=F64).reshape(2, 2)
    rgb, ir = Opinion.from_evidence(e[0]), Opinion.from_evidence(e[1])
    fused = gated_fusion(torch.tensor(g, dtype=F64), rgb.belief, ir.belief)
    Opinion(fused.belief, fused.uncertainty)
    assert float(fused.uncertainty) >= min(float(rgb.uncertainty), float(ir.uncertainty)) - 1e-12


def test_objectness_encoding_hand_values():
    opinion = Opinion(
        torch.tensor([[0.6, 0.2], [0.0, 0.0], [0.9, 0.0]], dtype=F64),
        torch.tensor([0.2, 1.0, 0.1], dtype=F64),
    )
    objectness = torch.tensor([0.5, float("nan"), 1.0], dtype=F64)  # NaN on an undetected frame is ignored
    detected = torch.tensor([True, False, True])
    encoded = objectness_encoding(opinion, objectness, detected)
    # Frame 0: b_uav' = 0.5 * 0.6 = 0.3, b_bg' = 0.2 + 0.5 * 0.6 = 0.5, u' = 0.2.
    torch.testing.assert_close(encoded.belief, torch.tensor([[0.3, 0.5], [0.0, 0.0], [0.9, 0.0]], dtype=F64))
    assert torch.equal(encoded.uncertainty, opinion.uncertainty)


def test_objectness_encoding_conserves_mass_and_is_differentiable():
    evidence = (torch.rand(6, 2, dtype=F64) * 9).requires_grad_()
    objectness = torch.rand(6, dtype=F64).requires_grad_()
    detected = torch.tensor([True, False, True, True, False, True])
    encoded = objectness_encoding(Opinion.from_evidence(evidence), objectness, detected)
    Opinion(encoded.belief.detach(), encoded.uncertainty.detach())
    encoded.belief[:, 1].sum().backward()
    assert torch.isfinite(objectness.grad).all() and (objectness.grad[~detected] == 0).all()


@pytest.mark.parametrize(
    "args, message",
    [
        ((Opinion.vacuous(2, num_classes=3), torch.ones(2), torch.ones(2, dtype=torch.bool)), "K = 2"),
        ((Opinion.vacuous(2), torch.ones(2), torch.ones(2)), "bool"),
        ((Opinion.vacuous(2), torch.ones(3), torch.ones(3, dtype=torch.bool)), "shape"),
        ((Opinion.vacuous(2), torch.tensor([1.5, 0.2]), torch.ones(2, dtype=torch.bool)), r"\[0, 1\]"),
        ((Opinion.vacuous(2), torch.tensor([float("nan"), 0.2]), torch.ones(2, dtype=torch.bool)), "NaN"),
    ],
)
def test_objectness_encoding_rejects_bad_input(args, message):
    with pytest.raises(ValueError, match=message):
        objectness_encoding(*args)


def test_kl_annealing_weight():
    assert [kl_annealing_weight(e) for e in (0, 1, 5, 9.5, 10, 15)] == [0.0, 0.1, 0.5, 0.95, 1.0, 1.0]
    assert kl_annealing_weight(2.5, anneal_epochs=5) == 0.5
    assert kl_annealing_weight(0, anneal_epochs=0) == 1.0
    assert kl_annealing_weight(1, anneal_epochs=2.5) == 0.4
    for bad in (
        {"epoch": -1},
        {"epoch": float("nan")},
        {"epoch": 1, "anneal_epochs": -2},
        {"epoch": 1, "anneal_epochs": "10"},
    ):
        with pytest.raises(ValueError):
            kl_annealing_weight(**bad)
