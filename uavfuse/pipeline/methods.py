"""Every method of the study applied to paired frames at once (DESIGN.md §3), vectorised over frames.

A method turns the streams' frame opinions into one :class:`MethodOutput`: a fused opinion, the
signal the uncertainty gate compares with θ_cls, the ranking score for AP, and the box chosen by
dynamic modality selection (DMS: the detecting stream with the lower σ̂²; boxes are never averaged).

- ``ir`` / ``rgb``: that stream's own opinion and box; gate signal u.
- ``naive``, ``abf``, ``dbf``, ``dbf_doc``: ``uavfuse.evidential.fuse`` over the streams in
  :data:`FUSION_ORDER` order; gate signal u_fused, except ``naive`` (1 − b_fused(uav)).
- ``gated``: ``g = gate(b_rgb, b_ir)``, ``b = g b_rgb + (1 − g) b_ir``; gate signal 1 − b_fused(uav).
- ``dms``: no fused belief; the selected stream's own opinion decides (its class condition and u),
  the score is −σ̂² of the selected stream.

Scores: P_fused(uav) = b_fused(uav) + u_fused / 2 for every belief method. ``encoding="objectness"``
moves (1 − o)·b_uav into background belief on each stream's detected frames before fusion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from uavfuse.errors import ConfigError
from uavfuse.evidential import Opinion, fuse, gated_fusion, objectness_encoding
from uavfuse.pipeline.paired import PairedFrames

STREAM_METHODS = {"ir": "infrared", "rgb": "visible"}
BELIEF_FUSION = ("naive", "abf", "dbf", "dbf_doc")
METHODS = ("ir", "rgb", *BELIEF_FUSION, "gated", "dms")
ENCODINGS = ("vacuous", "objectness")
FUSION_ORDER = ("visible", "infrared")
UNCERTAINTY_GATED = ("ir", "rgb", "abf", "dbf", "dbf_doc", "dms")

GateFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class MethodOutput:
    """A method's per-frame output (N paired frames).

    belief float64[N, 2], uncertainty float64[N]: the fused opinion (for ``dms`` the selected stream's);
    gate_signal float64[N]: compared with θ_cls (emit iff < θ); score float64[N]: ranking score for AP;
    source int64[N]: index into ``modalities`` of the stream whose box is used, −1 when none detected;
    box float64[N, 4] (NaN when source = −1), sigma2 float64[N] (+inf when none), in that stream's pixels.
    """

    method: str
    modalities: tuple[str, ...]
    belief: np.ndarray
    uncertainty: np.ndarray
    gate_signal: np.ndarray
    score: np.ndarray
    source: np.ndarray
    box: np.ndarray
    sigma2: np.ndarray

    @property
    def has_box(self) -> np.ndarray:
        return self.source >= 0

    @property
    def says_uav(self) -> np.ndarray:
        """The class condition b(uav) > b(bg)."""
        return self.belief[:, 0] > self.belief[:, 1]

    def emitted(self, theta: float) -> np.ndarray:
        """bool[N]: the output gate — a box exists, b(uav) > b(bg) and gate_signal < θ."""
        return self.has_box & self.says_uav & (self.gate_signal < theta)


def stream_opinions(paired: PairedFrames, encoding: str) -> dict[str, Opinion]:
    """Each stream's frame opinion (float64 tensors) under ``encoding``."""
    if encoding not in ENCODINGS:
        raise ConfigError(f"unknown opinion encoding {encoding!r}; expected one of {ENCODINGS}")
    opinions = {}
    for modality, s in paired.streams.items():
        opinion = Opinion(torch.from_numpy(s.belief), torch.from_numpy(s.uncertainty))
        if encoding == "objectness":
            detected = torch.from_numpy(s.detected)
            objectness = torch.from_numpy(np.where(s.detected, s.objectness, 1.0))
            opinion = objectness_encoding(opinion, objectness, detected)
        opinions[modality] = opinion
    return opinions


def select_modality(paired: PairedFrames, modalities: tuple[str, ...]) -> np.ndarray:
    """DMS: int64[N] index into ``modalities`` of the detecting stream with the lowest σ̂², −1 if none.
    Ties go to the first in ``modalities`` order."""
    sigma2 = np.stack([paired.stream(m).sigma2 for m in modalities], axis=1)
    detected = np.stack([paired.stream(m).detected for m in modalities], axis=1)
    best = np.argmin(np.where(detected, sigma2, np.inf), axis=1)
    return np.where(detected.any(axis=1), best, -1).astype(np.int64)


def _gather(paired: PairedFrames, modalities: tuple[str, ...], source: np.ndarray, field: str) -> np.ndarray:
    values = np.stack([getattr(paired.stream(m), field) for m in modalities], axis=1)
    picked = values[np.arange(len(source)), np.maximum(source, 0)]
    fill = np.inf if field == "sigma2" else np.nan
    mask = (source < 0).reshape((-1,) + (1,) * (picked.ndim - 1))
    return np.where(mask, fill, picked)


def apply_method(
    method: str,
    paired: PairedFrames,
    *,
    lam: float = 1.0,
    encoding: str = "vacuous",
    gate: GateFn | None = None,
) -> MethodOutput:
    """Run ``method`` (one of :data:`METHODS`) on all paired frames; ``gate`` is required for ``gated``."""
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; expected one of {METHODS}")
    opinions = stream_opinions(paired, encoding)
    if method in STREAM_METHODS:
        modalities: tuple[str, ...] = (STREAM_METHODS[method],)
        source = np.where(paired.stream(modalities[0]).detected, 0, -1).astype(np.int64)
    else:
        modalities = tuple(m for m in FUSION_ORDER if m in paired.streams) + tuple(
            m for m in paired.streams if m not in FUSION_ORDER
        )
        source = select_modality(paired, modalities)

    if method in STREAM_METHODS:
        fused = opinions[modalities[0]]
    elif method in BELIEF_FUSION:
        fused = fuse(method, [opinions[m] for m in modalities], lam=lam)
    elif method == "gated":
        if gate is None:
            raise ConfigError("method 'gated' needs the trained gate (the gate stage's artifact)")
        b_rgb, b_ir = opinions["visible"].belief, opinions["infrared"].belief
        with torch.no_grad():
            g = gate(b_rgb.float(), b_ir.float()).double()
        fused = gated_fusion(g, b_rgb, b_ir)
    else:  # dms: the selected stream's own opinion
        stacked_b = torch.stack([opinions[m].belief for m in modalities], dim=1)
        stacked_u = torch.stack([opinions[m].uncertainty for m in modalities], dim=1)
        pick = torch.from_numpy(np.maximum(source, 0))
        rows = torch.arange(len(pick))
        belief, uncertainty = stacked_b[rows, pick], stacked_u[rows, pick]
        vacuous = torch.from_numpy(source < 0)
        fused = Opinion(
            torch.where(vacuous[:, None], 0.0, belief).double(),
            torch.where(vacuous, 1.0, uncertainty).double(),
        )

    belief = fused.belief.numpy()
    uncertainty = fused.uncertainty.numpy()
    sigma2 = _gather(paired, modalities, source, "sigma2")
    gate_signal = uncertainty if method in UNCERTAINTY_GATED else 1.0 - belief[:, 0]
    score = -sigma2 if method == "dms" else fused.projected()[:, 0].numpy()
    return MethodOutput(
        method=method,
        modalities=modalities,
        belief=belief,
        uncertainty=uncertainty,
        gate_signal=gate_signal,
        score=score,
        source=source,
        box=_gather(paired, modalities, source, "box"),
        sigma2=sigma2,
    )
