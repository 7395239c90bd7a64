import lightning as L
import numpy as np
import pandas as pd
import pytest
import torch

from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evidential import GateMLP
from uavfuse.stages.gate import (
    GateConfig,
    GateStage,
    fused_uav_probability,
    gate_bce,
    gate_loader,
    gate_tensors,
    gate_training_table,
)


def _stream(b_uav, b_bg, exist, frames=None) -> pd.DataFrame:
    n = len(b_uav)
    return pd.DataFrame(
        {
            "sequence": ["s"] * n,
            "frame": np.arange(n) if frames is None else frames,
            "b_uav": b_uav,
            "b_bg": b_bg,
            "gt_exist": exist,
        }
    )


def _separable(n: int = 64):
    """Half the frames: RGB right (says uav, present); half: IR right (says bg, absent)."""
    half = n // 2
    rgb = _stream([0.9] * half + [0.7] * half, [0.0] * half + [0.1] * half, [True] * half + [False] * half)
    ir = _stream([0.0] * half + [0.1] * half, [0.9] * half + [0.7] * half, [False] * n)
    return rgb, ir


def test_join_and_presence_is_either_modality():
    rgb = _stream([0.5, 0.2, 0.1], [0.1, 0.1, 0.1], [True, False, False])
    ir = _stream([0.3, 0.4], [0.2, 0.2], [False, True], frames=[0, 1])
    table = gate_training_table(rgb, ir)
    assert table["frame"].tolist() == [0, 1] and table["present"].tolist() == [True, True]
    assert table[["b_uav_rgb", "b_uav_ir"]].to_numpy().tolist() == [[0.5, 0.3], [0.2, 0.4]]
    with pytest.raises(DatasetError, match="share no"):
        gate_training_table(rgb, ir.assign(sequence="other"))


def test_fused_probability_matches_hand_computation():
    gate = GateMLP()
    b_rgb = torch.tensor([[0.6, 0.2], [0.0, 0.0]])
    b_ir = torch.tensor([[0.1, 0.5], [0.0, 0.0]])
    g = gate(b_rgb, b_ir)
    b = g[:, None] * b_rgb + (1 - g[:, None]) * b_ir
    expected = b[:, 0] + (1 - b.sum(1)) / 2
    torch.testing.assert_close(fused_uav_probability(gate, b_rgb, b_ir), expected)
    assert fused_uav_probability(gate, b_rgb, b_ir)[1].item() == pytest.approx(0.5)  # both vacuous


def test_gate_training_reduces_bce_on_separable_records():
    L.seed_everything(0)
    rgb, ir = _separable()
    data = gate_tensors(gate_training_table(rgb, ir))
    cfg = GateConfig(epochs=40, lr=1e-2, batch_size=16)
    stage = GateStage(cfg)
    before = gate_bce(stage.gate, *data.tensors).item()
    trainer = L.Trainer(
        max_epochs=cfg.epochs,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
    )
    trainer.fit(stage, gate_loader(data, cfg, seed=0))
    after = gate_bce(stage.gate, *data.tensors).item()
    assert after < 0.6 * before
    with torch.no_grad():
        g = stage.gate(data.tensors[0], data.tensors[1])
    assert g[:32].min() > 0.8 and g[32:].max() < 0.2  # trusts RGB on the first half, IR on the second


def test_gate_config_validation():
    with pytest.raises(ConfigError):
        GateConfig(epochs=0)


def test_objectness_gate_learns_from_encoded_beliefs():
    """Under ``objectness`` a detecting stream's (1 − o)·b_uav moves into background belief; a stream
    without detection stays vacuous. Hand values: RGB o = 0.5 on frame 0, IR misses frame 0."""
    rgb = _stream([0.8, 0.6], [0.1, 0.2], [True, True]).assign(
        u=[0.1, 0.2], detected=[True, True], objectness=[0.5, 1.0]
    )
    ir = _stream([0.0, 0.7], [0.0, 0.1], [False, True]).assign(
        u=[1.0, 0.2], detected=[False, True], objectness=[np.nan, 0.25]
    )
    table = gate_training_table(rgb, ir, "objectness")
    np.testing.assert_allclose(table[["b_uav_rgb", "b_bg_rgb"]], [[0.4, 0.5], [0.6, 0.2]])
    np.testing.assert_allclose(table[["b_uav_ir", "b_bg_ir"]], [[0.0, 0.0], [0.175, 0.625]])
    vacuous = gate_training_table(rgb, ir)
    np.testing.assert_allclose(vacuous[["b_uav_rgb", "b_bg_rgb"]], [[0.8, 0.1], [0.6, 0.2]])
    with pytest.raises(ConfigError, match="encoding"):
        gate_training_table(rgb, ir, "softmax")
