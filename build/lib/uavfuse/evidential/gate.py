"""Learned gated fusion (DESIGN.md §3 ``gated``): ``g = sigmoid(MLP([b_rgb, b_ir]))``.

The MLP is 2K -> hidden -> 1 with a ReLU (K = 2, hidden = 16: 97 parameters). Its training (20
epochs, frozen backbones, BCE between ``P_fused(uav)`` and frame presence) belongs to the gate stage;
this module holds only the network and the fusion rule.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from uavfuse.evidential.opinion import Opinion


class GateMLP(nn.Module):
    """Gate network: ``forward(b_rgb [..., K], b_ir [..., K]) -> g [...]`` in (0, 1).

    Input order is fixed: RGB beliefs first, then IR, concatenated on the last axis. ``g`` weights the
    RGB stream in :func:`gated_fusion`. Default PyTorch initialisation.
    """

    def __init__(self, num_classes: int = 2, hidden: int = 16) -> None:
        super().__init__()
        if num_classes < 1 or hidden < 1:
            raise ValueError(f"GateMLP needs num_classes >= 1 and hidden >= 1, got {num_classes}, {hidden}")
        self.num_classes = num_classes
        self.net = nn.Sequential(nn.Linear(2 * num_classes, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, b_rgb: Tensor, b_ir: Tensor) -> Tensor:
        if b_rgb.shape != b_ir.shape or b_rgb.shape[-1:] != (self.num_classes,):
            raise ValueError(
                f"GateMLP expects b_rgb and b_ir of equal shape [..., {self.num_classes}], "
                f"got {tuple(b_rgb.shape)} and {tuple(b_ir.shape)}"
            )
        return torch.sigmoid(self.net(torch.cat((b_rgb, b_ir), dim=-1))).squeeze(-1)


def gated_fusion(g: Tensor, b_rgb: Tensor, b_ir: Tensor) -> Opinion:
    """``b = g b_rgb + (1 - g) b_ir``, ``u = 1 - sum_k b_k`` (clamped at 0 against rounding).

    ``g``: ``[...]`` in [0, 1]; ``b_rgb``, ``b_ir``: ``[..., K]`` beliefs of valid opinions (so
    ``sum_k b_k <= 1`` and the result is a valid opinion). dtype follows the inputs' promotion.
    """
    if b_rgb.shape != b_ir.shape or g.shape != b_rgb.shape[:-1]:
        raise ValueError(
            f"gated_fusion expects g [...] and beliefs [..., K] of matching shapes, got g {tuple(g.shape)}, "
            f"b_rgb {tuple(b_rgb.shape)}, b_ir {tuple(b_ir.shape)}"
        )
    weight = g.unsqueeze(-1)
    belief = weight * b_rgb + (1 - weight) * b_ir
    return Opinion._trusted(belief, (1 - belief.sum(dim=-1)).clamp_min(0))
