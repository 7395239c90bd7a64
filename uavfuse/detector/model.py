"""YOLOv5 v7.0 (plain PyTorch) with optional Gaussian box-variance and evidential (Dirichlet) heads.

Architecture: yolov5s.yaml v7.0, scaled by ``depth_multiple`` (repeats ``max(round(n·d), 1)``) and
``width_multiple`` (channels ``ceil(c·w / 8)·8``). Module indexing and names are the reference's
(``model.0`` … ``model.24``; Detect ``model.24.m.<i>``, buffer ``model.24.anchors`` [L, A, 2] in grid units
= pixels / stride), so an official v7.0 ``state_dict`` loads key for key (:mod:`.checkpoint`).

Levels: ``levels`` ⊆ (3, 4, 5) picks which of P3/8, P4/16, P5/32 get detection convs; Detect's ``m.<i>``
serves ``levels[i]``. Layers above the highest level's output (P3: layer 17, P4: 20, P5: 23) are
``nn.Identity`` placeholders that are never called, so indexing and the other keys stay official; e.g.
``levels=(3, 4)`` makes layers 21–23 placeholders and Detect has 2 convs. The backbone always reaches
P5/32, so inputs must have H and W divisible by 32 (:data:`NETWORK_STRIDE`).

Strides are fixed at ``2**level`` (8/16/32): the architecture is fixed, so the reference's dummy-forward
measurement would always give these; tests check the output grids against them. Detect biases get the
reference init (objectness ``+= log(8 / (640 / s)²)``, class ``+= log(0.6 / (nc − 0.99))``) and anchor
levels the reference order check.

Heads (DESIGN.md §3), each a separate 1×1 conv per level inside Detect so official keys are untouched:
- ``var`` (``gaussian=True``): log σ² per box coordinate (x, y, w, h; same order as ``raw[..., :4]``) per
  anchor — the space σ² is measured in is fixed by the loss (``loss.py``). Computed in float32 with
  autocast off, bounded smoothly as ``7·tanh(z / 7)`` ∈ [−7, 7]: slope 1 at 0 and positive wherever float32
  tanh has not rounded to ±1 (|z| ≲ 60), unlike a hard clamp's zero gradient outside the range. Init
  weights N(0, 1e-3²), bias 0 → log σ² ≈ 0 with small non-zero gradients to the body.
- ``evi`` (``evidential=True``): K = 2 evidence values per anchor, class order [uav, background],
  ``relu`` (default) or ``softplus`` of a linear map, float32. Init weights N(0, 1e-3²), bias 1 → initial
  evidence ≈ 1 (relu) or ≈ 1.31 (softplus) for both classes.

Output layout (the reference Detect's, not decoded): ``raw[l]`` [B, A, H/s, W/s, 5 + nc] holding
(tx, ty, tw, th, obj_logit, cls_logits…); decoding, loss and NMS live in the sibling modules.
"""

from __future__ import annotations

import copy
import math
from contextlib import nullcontext
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn
from torch.utils.flop_counter import FlopCounterMode

from uavfuse.detector.anchors import check_anchor_order, default_anchors
from uavfuse.detector.layers import C3, SPPF, Concat, Conv
from uavfuse.errors import ConfigError

#: (from, repeats, module, args) per layer 0–23 of yolov5s.yaml v7.0 (channels before width scaling).
ARCHITECTURE: tuple[tuple[int | tuple[int, int], int, str, tuple[Any, ...]], ...] = (
    (-1, 1, "Conv", (64, 6, 2, 2)),  # 0 P1/2
    (-1, 1, "Conv", (128, 3, 2)),  # 1 P2/4
    (-1, 3, "C3", (128,)),  # 2
    (-1, 1, "Conv", (256, 3, 2)),  # 3 P3/8
    (-1, 6, "C3", (256,)),  # 4
    (-1, 1, "Conv", (512, 3, 2)),  # 5 P4/16
    (-1, 9, "C3", (512,)),  # 6
    (-1, 1, "Conv", (1024, 3, 2)),  # 7 P5/32
    (-1, 3, "C3", (1024,)),  # 8
    (-1, 1, "SPPF", (1024, 5)),  # 9
    (-1, 1, "Conv", (512, 1, 1)),  # 10
    (-1, 1, "Upsample", ()),  # 11
    ((-1, 6), 1, "Concat", ()),  # 12
    (-1, 3, "C3", (512, False)),  # 13
    (-1, 1, "Conv", (256, 1, 1)),  # 14
    (-1, 1, "Upsample", ()),  # 15
    ((-1, 4), 1, "Concat", ()),  # 16
    (-1, 3, "C3", (256, False)),  # 17 P3/8 out
    (-1, 1, "Conv", (256, 3, 2)),  # 18
    ((-1, 14), 1, "Concat", ()),  # 19
    (-1, 3, "C3", (512, False)),  # 20 P4/16 out
    (-1, 1, "Conv", (512, 3, 2)),  # 21
    ((-1, 10), 1, "Concat", ()),  # 22
    (-1, 3, "C3", (1024, False)),  # 23 P5/32 out
)
#: Index of the layer whose output feeds the head of each pyramid level.
LEVEL_LAYER: dict[int, int] = {3: 17, 4: 20, 5: 23}
DETECT_INDEX = 24
NETWORK_STRIDE = 32
#: (depth_multiple, width_multiple) of the named variants; ``tiny`` is for tests and CPU smoke runs.
VARIANTS: dict[str, tuple[float, float]] = {
    "n": (0.33, 0.25),
    "s": (0.33, 0.50),
    "m": (0.67, 0.75),
    "l": (1.0, 1.0),
    "x": (1.33, 1.25),
    "tiny": (0.33, 0.125),
}
LOG_VAR_LIMIT = 7.0
EVIDENCE_ACTIVATIONS = ("relu", "softplus")
NUM_EVIDENCE_CLASSES = 2
BOX_COORDS = 4
PARAMETER_GROUPS = ("backbone", "detect", "var", "evidence")


class DetectorOutput(NamedTuple):
    """Per-level outputs, level order = ``model.levels``; A anchors, H/s × W/s grid cells.

    raw: [B, A, Hl, Wl, 5 + nc] (tx, ty, tw, th, obj_logit, cls_logits…), undecoded, in the autocast dtype.
    log_var: [B, A, Hl, Wl, 4] float32 log σ² of (x, y, w, h) in [−7, 7], or None without that head.
    evidence: [B, A, Hl, Wl, 2] float32 evidence ≥ 0 for [uav, background], or None without that head.
    """

    raw: list[Tensor]
    log_var: list[Tensor] | None
    evidence: list[Tensor] | None


def make_divisible(x: float, divisor: int = 8) -> int:
    """Smallest multiple of ``divisor`` that is >= ``x``."""
    return math.ceil(x / divisor) * divisor


class FP32Conv2d(nn.Conv2d):
    """Conv2d evaluated in float32 with autocast disabled, whatever the input and parameter dtypes."""

    def forward(self, x: Tensor) -> Tensor:
        device_type = x.device.type
        ctx = (
            torch.autocast(device_type=device_type, enabled=False)
            if torch.amp.is_autocast_available(device_type)
            else nullcontext()
        )
        with ctx:
            bias = None if self.bias is None else self.bias.float()
            return self._conv_forward(x.float(), self.weight.float(), bias)


class Detect(nn.Module):
    """Per-level 1×1 prediction convs ``m`` (+ optional ``var`` and ``evi`` heads); see the module docstring.

    ``anchors_grid`` [L, A, 2] is in grid units; ``strides`` [L] pixels (used for the bias init only).
    """

    def __init__(
        self,
        num_classes: int,
        anchors_grid: Tensor,
        channels: tuple[int, ...],
        strides: tuple[float, ...],
        gaussian: bool = False,
        evidential: bool = False,
        evidence_activation: str = "relu",
    ) -> None:
        super().__init__()
        self.nc = num_classes
        self.no = num_classes + 5
        self.nl, self.na = int(anchors_grid.shape[0]), int(anchors_grid.shape[1])
        self.evidence_activation = evidence_activation
        self.register_buffer("anchors", anchors_grid.clone().float())
        self.m = nn.ModuleList(nn.Conv2d(c, self.na * self.no, 1) for c in channels)
        self.var = (
            nn.ModuleList(FP32Conv2d(c, self.na * BOX_COORDS, 1) for c in channels) if gaussian else None
        )
        self.evi = (
            nn.ModuleList(FP32Conv2d(c, self.na * NUM_EVIDENCE_CLASSES, 1) for c in channels)
            if evidential
            else None
        )
        self._init_biases(strides)

    @torch.no_grad()
    def _init_biases(self, strides: tuple[float, ...]) -> None:
        for conv, s in zip(self.m, strides, strict=True):
            b = conv.bias.view(self.na, self.no)
            b[:, 4] += math.log(8 / (640 / s) ** 2)
            b[:, 5:] += math.log(0.6 / (self.nc - 0.99))
        for conv in self.var or ():
            nn.init.normal_(conv.weight, std=1e-3)
            nn.init.zeros_(conv.bias)
        for conv in self.evi or ():
            nn.init.normal_(conv.weight, std=1e-3)
            nn.init.constant_(conv.bias, 1.0)

    def _split(self, t: Tensor, k: int) -> Tensor:
        """[B, A·k, H, W] → [B, A, H, W, k] (channel index = anchor · k + component, as the reference)."""
        b, _, h, w = t.shape
        return t.view(b, self.na, k, h, w).permute(0, 1, 3, 4, 2).contiguous()

    def forward(self, xs: list[Tensor]) -> DetectorOutput:
        raw = [self._split(conv(x), self.no) for conv, x in zip(self.m, xs, strict=True)]
        log_var = None
        if self.var is not None:
            log_var = [
                LOG_VAR_LIMIT * torch.tanh(self._split(conv(x), BOX_COORDS) / LOG_VAR_LIMIT)
                for conv, x in zip(self.var, xs, strict=True)
            ]
        evidence = None
        if self.evi is not None:
            act = torch.relu if self.evidence_activation == "relu" else nn.functional.softplus
            evidence = [
                act(self._split(conv(x), NUM_EVIDENCE_CLASSES)) for conv, x in zip(self.evi, xs, strict=True)
            ]
        return DetectorOutput(raw, log_var, evidence)


def _build_layer(
    kind: str, args: tuple[Any, ...], n: int, c_in: list[int], width: float
) -> tuple[nn.Module, int]:
    """One layer of :data:`ARCHITECTURE` and its output channels, given its input channels."""
    if kind == "Upsample":
        return nn.Upsample(scale_factor=2, mode="nearest"), c_in[0]
    if kind == "Concat":
        return Concat(1), sum(c_in)
    c2 = make_divisible(args[0] * width)
    if kind == "Conv":
        return Conv(c_in[0], c2, *args[1:]), c2
    if kind == "C3":
        return C3(c_in[0], c2, n, *args[1:]), c2
    if kind == "SPPF":
        return SPPF(c_in[0], c2, *args[1:]), c2
    raise ValueError(f"unknown layer kind {kind!r}")


def _as_levels(levels: Any) -> tuple[int, ...]:
    lv = tuple(int(v) for v in levels)
    if not lv or any(v not in LEVEL_LAYER for v in lv) or list(lv) != sorted(set(lv)):
        raise ConfigError(f"levels must be a strictly increasing non-empty subset of (3, 4, 5), got {levels}")
    return lv


def _as_anchors(anchors: Any, levels: tuple[int, ...]) -> Tensor:
    if anchors is None:
        a = default_anchors(levels)
    elif isinstance(anchors, Tensor):
        a = anchors.detach().cpu().double().numpy()
    else:
        a = np.asarray(anchors, dtype=np.float64)
    if a.ndim != 3 or a.shape[0] != len(levels) or a.shape[1] < 1 or a.shape[2] != 2:
        raise ConfigError(
            f"anchors must be pixels [L={len(levels)}, A, 2] for levels {levels}, got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ConfigError("anchors must be finite and > 0 pixels")
    return torch.as_tensor(a, dtype=torch.float32)


class YOLOv5(nn.Module):
    """YOLOv5 v7.0 detector; see the module docstring for layout, levels, heads and conventions.

    Attributes: ``num_classes``, ``levels`` (tuple), ``strides`` [L] float32 pixels (non-persistent buffer),
    ``anchors_px`` [L, A, 2] pixels (property, from the ``model.24.anchors`` buffer), ``config`` (kwargs
    that rebuild an identical architecture: ``YOLOv5(**model.config)``).
    """

    def __init__(
        self,
        depth_multiple: float = 0.33,
        width_multiple: float = 0.50,
        num_classes: int = 1,
        gaussian: bool = False,
        evidential: bool = False,
        *,
        anchors: Any = None,
        levels: Any = (3, 4, 5),
        in_channels: int = 3,
        evidence_activation: str = "relu",
    ) -> None:
        super().__init__()
        if depth_multiple <= 0 or width_multiple <= 0:
            raise ConfigError(f"depth/width multiples must be > 0, got {depth_multiple}, {width_multiple}")
        if num_classes < 1 or in_channels < 1:
            raise ConfigError(f"need num_classes >= 1 and in_channels >= 1, got {num_classes}, {in_channels}")
        if evidence_activation not in EVIDENCE_ACTIVATIONS:
            raise ConfigError(
                f"evidence_activation must be one of {EVIDENCE_ACTIVATIONS}, got {evidence_activation!r}"
            )
        self.levels = _as_levels(levels)
        self.num_classes = int(num_classes)
        self.in_channels = int(in_channels)
        strides = torch.tensor([2.0**lv for lv in self.levels])
        anchors_px = check_anchor_order(_as_anchors(anchors, self.levels), strides)
        self.register_buffer("strides", strides, persistent=False)
        self.config: dict[str, Any] = {
            "depth_multiple": float(depth_multiple),
            "width_multiple": float(width_multiple),
            "num_classes": self.num_classes,
            "gaussian": bool(gaussian),
            "evidential": bool(evidential),
            "anchors": anchors_px.tolist(),
            "levels": self.levels,
            "in_channels": self.in_channels,
            "evidence_activation": evidence_activation,
        }

        self._top = LEVEL_LAYER[self.levels[-1]]
        channels = [self.in_channels]  # channels[i + 1] = output channels of layer i
        layers: list[nn.Module] = []
        for i, (src, n, kind, args) in enumerate(ARCHITECTURE):
            if i > self._top:
                layers.append(nn.Identity())
                continue
            c_in = [
                channels[i] if j == -1 else channels[j + 1] for j in ((src,) if isinstance(src, int) else src)
            ]
            repeats = max(round(n * depth_multiple), 1)
            layer, c_out = _build_layer(kind, args, repeats, c_in, width_multiple)
            layers.append(layer)
            channels.append(c_out)
        head_channels = tuple(channels[LEVEL_LAYER[lv] + 1] for lv in self.levels)
        layers.append(
            Detect(
                self.num_classes,
                anchors_px / strides.view(-1, 1, 1),
                head_channels,
                tuple(strides.tolist()),
                gaussian,
                evidential,
                evidence_activation,
            )
        )
        self.model = nn.ModuleList(layers)
        self._sources = {i: src for i, (src, *_rest) in enumerate(ARCHITECTURE) if not isinstance(src, int)}
        self._keep = {j for src in self._sources.values() for j in src if j >= 0} | {
            LEVEL_LAYER[lv] for lv in self.levels
        }

    @classmethod
    def variant(cls, name: str, **kwargs: Any) -> YOLOv5:
        """A named variant (:data:`VARIANTS`: n, s, m, l, x, tiny); ``kwargs`` go to the constructor."""
        if name not in VARIANTS:
            raise ConfigError(f"unknown YOLOv5 variant {name!r}; choose one of {sorted(VARIANTS)}")
        depth, width = VARIANTS[name]
        return cls(depth, width, **kwargs)

    @property
    def detect(self) -> Detect:
        return self.model[DETECT_INDEX]

    @property
    def anchors_px(self) -> Tensor:
        """Anchors [L, A, 2] in pixels (buffer × stride)."""
        return self.detect.anchors * self.strides.view(-1, 1, 1)

    @property
    def num_anchors(self) -> int:
        return self.detect.na

    def forward(self, x: Tensor) -> DetectorOutput:
        """``x`` [B, in_channels, H, W] with H, W divisible by 32 → :class:`DetectorOutput`."""
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected input [B, {self.in_channels}, H, W], got {tuple(x.shape)}")
        if x.shape[2] % NETWORK_STRIDE or x.shape[3] % NETWORK_STRIDE:
            raise ValueError(f"input H, W must be multiples of {NETWORK_STRIDE}, got {tuple(x.shape[2:])}")
        kept: dict[int, Tensor] = {}
        for i in range(self._top + 1):
            src = self._sources.get(i)
            x = self.model[i](x if src is None else [x if j == -1 else kept[j] for j in src])
            if i in self._keep:
                kept[i] = x
        return self.detect([kept[LEVEL_LAYER[lv]] for lv in self.levels])

    def parameter_groups(self) -> dict[str, list[nn.Parameter]]:
        """Disjoint parameter groups covering the model: ``backbone`` (layers 0–23, backbone + neck),
        ``detect`` (Detect ``m``), and where present ``var`` (Gaussian head) and ``evidence`` (evidential
        head)."""
        d = self.detect
        groups = {
            "backbone": [p for layer in self.model[:DETECT_INDEX] for p in layer.parameters()],
            "detect": list(d.m.parameters()),
        }
        if d.var is not None:
            groups["var"] = list(d.var.parameters())
        if d.evi is not None:
            groups["evidence"] = list(d.evi.parameters())
        return groups

    def group_parameters(self, *names: str) -> list[nn.Parameter]:
        """Parameters of the named groups (:data:`PARAMETER_GROUPS`), in that order."""
        groups = self.parameter_groups()
        missing = [n for n in names if n not in groups]
        if missing:
            raise ConfigError(f"model has no parameter group(s) {missing}; it has {sorted(groups)}")
        return [p for n in names for p in groups[n]]

    def set_trainable(self, *names: str) -> None:
        """``requires_grad`` True for the named groups, False for all others. Batch-norm running statistics
        of frozen layers still update in train mode: call ``.eval()`` on those modules to freeze them too."""
        trainable = {id(p) for p in self.group_parameters(*names)}
        for p in self.parameters():
            p.requires_grad_(id(p) in trainable)


def fold_for_inference(model: YOLOv5) -> YOLOv5:
    """``model`` itself, in eval mode with every Conv's batch norm folded into its convolution
    (:meth:`~uavfuse.detector.layers.Conv.fold_batch_norm`, in place) and its SiLU applied in place on
    the convolution's fresh output (the same values, one buffer fewer per layer): the same outputs up to
    float rounding, about 1.3× the frames per second on a CPU. The folded network does not train."""
    model.eval()
    for module in model.modules():
        if isinstance(module, Conv):
            module.fold_batch_norm()
            if isinstance(module.act, nn.SiLU):
                module.act.inplace = True
    return model


def inference_copy(model: YOLOv5) -> YOLOv5:
    """:func:`fold_for_inference` of a copy of ``model`` (``model`` is left as it is)."""
    return fold_for_inference(copy.deepcopy(model))


def count_parameters(model: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameter elements (``requires_grad`` ones only if ``trainable_only``)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def flops(model: YOLOv5, hw: tuple[int, int] = (640, 640)) -> float:
    """GFLOPs of one forward pass on a single ``hw`` = (H, W) image, counted by
    ``torch.utils.flop_counter.FlopCounterMode`` (which counts 2 FLOPs per multiply-accumulate, i.e. the
    GFLOPs = 2 × MACs convention) on a meta-device copy (shapes only, no compute). Counted: convolutions
    (the only matmul-like ops here); not counted: conv biases, batch norm, SiLU, pooling, upsampling."""
    meta = copy.deepcopy(model).to("meta").eval()
    x = torch.zeros(1, model.in_channels, *hw, device="meta")
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        meta(x)
    return counter.get_total_flops() / 1e9
