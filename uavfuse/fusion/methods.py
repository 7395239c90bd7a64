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

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import torch

from uavfuse.errors import ConfigError
from uavfuse.evidential import Opinion, encode_opinion, fuse, gated_fusion
from uavfuse.records.paired import PairedFrames

STREAM_METHODS = {"ir": "infrared", "rgb": "visible"}
BELIEF_FUSION = ("naive", "abf", "dbf", "dbf_doc")
METHODS = ("ir", "rgb", *BELIEF_FUSION, "gated", "dms")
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

    @functools.cached_property
    def projected(self) -> np.ndarray:
        """float64[N, 2]: the projected probability P = b + u / K of the method's opinion."""
        opinion = Opinion(torch.from_numpy(self.belief), torch.from_numpy(self.uncertainty))
        return opinion.projected().numpy()

    def emitted(self, theta: float) -> np.ndarray:
        """bool[N]: the output gate — a box exists, b(uav) > b(bg) and gate_signal < θ."""
        return self.has_box & self.says_uav & (self.gate_signal < theta)


def encode(opinion: Opinion, objectness: torch.Tensor, detected: torch.Tensor, encoding: str) -> Opinion:
    """A stream's frame opinion under ``encoding`` (``vacuous``: as recorded; ``objectness``: see module)."""
    try:
        return encode_opinion(opinion, objectness, detected, encoding)
    except ValueError as err:
        raise ConfigError(str(err)) from err


def stream_opinions(paired: PairedFrames, encoding: str) -> dict[str, Opinion]:
    """Each stream's frame opinion (float64 tensors) under ``encoding``."""
    return {
        m: encode(
            Opinion(torch.from_numpy(s.belief), torch.from_numpy(s.uncertainty)),
            torch.from_numpy(s.objectness),
            torch.from_numpy(s.detected),
            encoding,
        )
        for m, s in paired.streams.items()
    }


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


def fused_opinion(
    method: str,
    opinions: Mapping[str, Opinion],
    modalities: tuple[str, ...],
    source: torch.Tensor,
    *,
    lam: float = 1.0,
    gate: GateFn | None = None,
) -> Opinion:
    """The method's opinion per frame from the streams' ``opinions`` (batch [N]); ``source`` int64[N]
    indexes ``modalities`` (−1: no stream detected) and serves ``dms``. Shared by the evaluation (records)
    and the streaming path (``uavfuse.bench``), so both make the same decisions."""
    if method in STREAM_METHODS:
        return opinions[modalities[0]]
    if method in BELIEF_FUSION:
        return fuse(method, [opinions[m] for m in modalities], lam=lam)
    if method == "gated":
        if gate is None:
            raise ConfigError("method 'gated' needs the trained gate (the gate stage's artifact)")
        b_rgb, b_ir = opinions["visible"].belief, opinions["infrared"].belief
        with torch.no_grad():
            g = gate(b_rgb.float(), b_ir.float()).to(b_rgb.dtype)
        return gated_fusion(g, b_rgb, b_ir)
    rows = torch.arange(len(source), device=source.device)
    pick = source.clamp_min(0)
    belief = torch.stack([opinions[m].belief for m in modalities], dim=1)[rows, pick]
    uncertainty = torch.stack([opinions[m].uncertainty for m in modalities], dim=1)[rows, pick]
    none = source < 0
    return Opinion(torch.where(none[:, None], 0.0, belief), torch.where(none, 1.0, uncertainty))


def gate_signal(method: str, opinion: Opinion) -> torch.Tensor:
    """What the output gate compares with θ_cls: u, or 1 − b(uav) for ``naive`` and ``gated``."""
    return opinion.uncertainty if method in UNCERTAINTY_GATED else 1.0 - opinion.belief[..., 0]


def ranking_score(method: str, opinion: Opinion, sigma2: torch.Tensor) -> torch.Tensor:
    """AP's ranking score: P(uav) = b(uav) + u / 2, or −σ̂² of the selected box for ``dms``."""
    return -sigma2 if method == "dms" else opinion.projected()[..., 0]


def method_modalities(method: str, available) -> tuple[str, ...]:
    """The streams a method reads, in fusion order (:data:`FUSION_ORDER` first, then any others)."""
    if method in STREAM_METHODS:
        return (STREAM_METHODS[method],)
    return tuple(m for m in FUSION_ORDER if m in available) + tuple(
        m for m in available if m not in FUSION_ORDER
    )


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
    modalities = method_modalities(method, tuple(paired.streams))
    source = select_modality(paired, modalities)
    fused = fused_opinion(method, opinions, modalities, torch.from_numpy(source), lam=lam, gate=gate)
    sigma2 = _gather(paired, modalities, source, "sigma2")
    return MethodOutput(
        method=method,
        modalities=modalities,
        belief=fused.belief.numpy(),
        uncertainty=fused.uncertainty.numpy(),
        gate_signal=gate_signal(method, fused).numpy(),
        score=ranking_score(method, fused, torch.from_numpy(sigma2)).numpy(),
        source=source,
        box=_gather(paired, modalities, source, "box"),
        sigma2=sigma2,
    )
