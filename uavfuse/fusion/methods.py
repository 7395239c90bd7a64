"""Every method of the study on a batch of frames (DESIGN.md §3): one torch implementation, vectorised.

A decision rule is one frozen value, :class:`Method` (the method's name, its λ and the opinion
encoding), that the evaluation, ``uavfuse detect``, the bench and the studies pass around.
:func:`decide` turns the streams' per-frame outputs (:class:`StreamOutputs`, tensors over N frames,
from records or from live detections) into one :class:`Decisions`: a fused opinion, the signal the
uncertainty gate compares with θ_cls, the ranking score for AP, and the box chosen by dynamic modality
selection (DMS: the detecting stream with the lower σ̂²; ties to the first in fusion order; boxes are
never averaged). :func:`apply_method` runs it on :class:`~uavfuse.records.paired.PairedFrames`: the
evaluation's records, and the live records of ``detect`` (which the bench times).

- ``ir`` / ``rgb``: that stream's own opinion and box; gate signal u.
- ``naive``, ``abf``, ``dbf``, ``dbf_doc``: ``uavfuse.evidential.fuse`` over the streams in
  :data:`FUSION_ORDER` order; gate signal u_fused, except ``naive`` (1 − b_fused(uav)).
- ``gated``: ``g = gate(b_rgb, b_ir)``, ``b = g b_rgb + (1 − g) b_ir``; gate signal 1 − b_fused(uav).
- ``dms``: no fused belief; the selected stream's own opinion decides (its class condition and u),
  the score is −σ̂² of the selected stream.

Scores: P_fused(uav) = b_fused(uav) + u_fused / 2 for every belief method. ``encoding="objectness"``
moves (1 − o)·b_uav into background belief on each stream's detected frames before fusion. The output
gate (:meth:`Decisions.emitted`): a box exists, b(uav) > b(bg) and the gate signal < θ.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from uavfuse.errors import ConfigError
from uavfuse.evidential import ENCODINGS, Opinion, conflict, encode_opinion, fuse, gated_fusion
from uavfuse.names import BELIEF_FUSION, FUSION_ORDER, METHODS, STREAM_METHODS
from uavfuse.records.paired import PairedFrames, StreamFrames

UNCERTAINTY_GATED = ("ir", "rgb", "abf", "dbf", "dbf_doc", "dms")
LAMBDA_METHODS = ("dbf", "dbf_doc")  # the methods whose fusion takes λ (the conflict discount)

GateFn = Callable[[Tensor, Tensor], Tensor]


class StreamOutputs(NamedTuple):
    """One stream's per-frame outputs, tensors over N frames on one device: detected bool [N]; box
    [N, 4] in the stream's pixels (NaN when not detected); objectness [N] (any value when not detected);
    belief [N, 2] ``[uav, background]`` and uncertainty [N] (the vacuous opinion when not detected);
    sigma2 [N] (+inf when not detected)."""

    detected: Tensor
    box: Tensor
    objectness: Tensor
    belief: Tensor
    uncertainty: Tensor
    sigma2: Tensor

    @classmethod
    def of(cls, stream: StreamFrames) -> StreamOutputs:
        """The records' numpy arrays of one stream, viewed as tensors (no copy)."""
        return cls(
            *(
                torch.from_numpy(getattr(stream, f))
                for f in ("detected", "box", "objectness", "belief", "uncertainty", "sigma2")
            )
        )


def says_uav(belief: Tensor) -> Tensor:
    """The class condition b(uav) > b(bg), [...]."""
    return belief[..., 0] > belief[..., 1]


class Decisions(NamedTuple):
    """A method's per-frame decisions (tensors over N frames): belief [N, 2] and uncertainty [N] (the
    fused opinion; ``dms``: the selected stream's); gate_signal [N] (compared with θ_cls); score [N]
    (AP's ranking score); source int64 [N] (index into ``modalities`` of the stream whose box is used,
    −1 when none detected); box [N, 4] and sigma2 [N] of that stream (NaN / +inf when none)."""

    modalities: tuple[str, ...]
    belief: Tensor
    uncertainty: Tensor
    gate_signal: Tensor
    score: Tensor
    source: Tensor
    box: Tensor
    sigma2: Tensor

    def emitted(self, theta: float) -> Tensor:
        """bool [N]: the output gate — a box exists, b(uav) > b(bg) and gate_signal < θ."""
        return (self.source >= 0) & says_uav(self.belief) & (self.gate_signal < theta)


def encode(opinion: Opinion, objectness: Tensor, detected: Tensor, encoding: str) -> Opinion:
    """A stream's frame opinion under ``encoding`` (``vacuous``: as recorded; ``objectness``: see module)."""
    try:
        return encode_opinion(opinion, objectness, detected, encoding)
    except ValueError as err:
        raise ConfigError(str(err)) from err


def stream_opinion(stream: StreamOutputs, encoding: str) -> Opinion:
    """One stream's frame opinion under ``encoding``."""
    return encode(Opinion(stream.belief, stream.uncertainty), stream.objectness, stream.detected, encoding)


def stream_opinions(paired: PairedFrames, encoding: str) -> dict[str, Opinion]:
    """Each stream's frame opinion (float64 tensors) under ``encoding``."""
    return {m: stream_opinion(StreamOutputs.of(s), encoding) for m, s in paired.streams.items()}


def stream_conflict(paired: PairedFrames, encoding: str) -> np.ndarray:
    """C per frame (float64 [N]) between the visible and the infrared opinion under ``encoding``."""
    opinions = stream_opinions(paired, encoding)
    return conflict(*(opinions[m] for m in FUSION_ORDER)).numpy()


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; expected one of {METHODS}")
    return method


@dataclass(frozen=True)
class Method:
    """A decision rule: ``name`` (one of :data:`METHODS`), ``lam`` (λ > 0, the conflict discount of the
    DBF methods; the others ignore it) and ``encoding`` (one of ``ENCODINGS``: how a stream's detection
    becomes its frame opinion). Hashable, so it keys θ_cls and results; ConfigError for a bad field."""

    name: str
    lam: float = 1.0
    encoding: str = "vacuous"

    def __post_init__(self) -> None:
        check_method(self.name)
        if self.encoding not in ENCODINGS:
            raise ConfigError(f"unknown encoding {self.encoding!r}; expected one of {ENCODINGS}")
        if (
            isinstance(self.lam, bool)
            or not isinstance(self.lam, numbers.Real)
            or not 0 < self.lam < math.inf
        ):
            raise ConfigError(f"method {self.name}: λ must be a finite number > 0, got {self.lam!r}")
        object.__setattr__(self, "lam", float(self.lam))


def gate_inputs(paired: PairedFrames, encoding: str) -> tuple[Tensor, Tensor, Tensor]:
    """What the ``gated`` method's gate reads and learns from on paired frames: b_rgb [N, 2] and b_ir
    [N, 2] (float32, under ``encoding``) and presence [N] (float32: present in either modality)."""
    opinions = stream_opinions(paired, encoding)
    present = np.logical_or(paired.stream("visible").gt_exist, paired.stream("infrared").gt_exist)
    return (
        opinions["visible"].belief.float(),
        opinions["infrared"].belief.float(),
        torch.from_numpy(present.astype(np.float32)),
    )


def method_modalities(method: str, available: Sequence[str]) -> tuple[str, ...]:
    """The streams a method reads, in fusion order (:data:`FUSION_ORDER` first, then any others)."""
    if check_method(method) in STREAM_METHODS:
        return (STREAM_METHODS[method],)
    return tuple(m for m in FUSION_ORDER if m in available) + tuple(
        m for m in available if m not in FUSION_ORDER
    )


def required_modalities(method: str, available: Sequence[str]) -> tuple[str, ...]:
    """The streams ``method`` cannot run without: its own (``ir``/``rgb``), else both of FUSION_ORDER."""
    modalities = method_modalities(method, available)
    return modalities if method in STREAM_METHODS else tuple(dict.fromkeys((*FUSION_ORDER, *modalities)))


def fused_opinion(
    method: str,
    opinions: Mapping[str, Opinion],
    modalities: tuple[str, ...],
    source: Tensor,
    *,
    lam: float = 1.0,
    gate: GateFn | None = None,
) -> Opinion:
    """The method's opinion per frame from the streams' ``opinions`` (batch [N]); ``source`` int64 [N]
    indexes ``modalities`` (−1: no stream detected) and serves ``dms``."""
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


def gate_signal(method: str, opinion: Opinion) -> Tensor:
    """What the output gate compares with θ_cls: u, or 1 − b(uav) for ``naive`` and ``gated``."""
    return opinion.uncertainty if method in UNCERTAINTY_GATED else 1.0 - opinion.belief[..., 0]


def ranking_score(method: str, opinion: Opinion, sigma2: Tensor) -> Tensor:
    """AP's ranking score: P(uav) = b(uav) + u / 2, or −σ̂² of the selected box for ``dms``."""
    return -sigma2 if method == "dms" else opinion.projected()[..., 0]


def decide(method: Method, streams: Mapping[str, StreamOutputs], *, gate: GateFn | None = None) -> Decisions:
    """``method`` on every frame of ``streams`` ({modality: outputs}); ``gate`` is required for
    ``gated``. ConfigError for a missing stream."""
    name = method.name
    modalities = method_modalities(name, tuple(streams))
    needed = required_modalities(name, tuple(streams))
    if any(m not in streams for m in needed):
        raise ConfigError(f"method {name!r} needs the streams {list(needed)}; got {sorted(streams)}")
    opinions = {m: stream_opinion(streams[m], method.encoding) for m in needed}
    detected = torch.stack([streams[m].detected for m in modalities], dim=1)  # [N, M]
    sigma2 = torch.stack([streams[m].sigma2 for m in modalities], dim=1)
    any_detected = detected.any(dim=1)
    best = torch.where(detected, sigma2, torch.inf).argmin(dim=1)  # ties: the first in modalities order
    source = torch.where(any_detected, best, -1)
    rows = torch.arange(len(source), device=source.device)
    pick = source.clamp_min(0)
    box = torch.stack([streams[m].box for m in modalities], dim=1)[rows, pick]
    box = torch.where(any_detected[:, None], box, torch.nan)
    chosen_sigma2 = torch.where(any_detected, sigma2[rows, pick], torch.inf)
    fused = fused_opinion(name, opinions, modalities, source, lam=method.lam, gate=gate)
    return Decisions(
        modalities=modalities,
        belief=fused.belief,
        uncertainty=fused.uncertainty,
        gate_signal=gate_signal(name, fused),
        score=ranking_score(name, fused, chosen_sigma2),
        source=source,
        box=box,
        sigma2=chosen_sigma2,
    )


@dataclass(frozen=True)
class MethodOutput:
    """A method's per-frame output on N paired frames: :class:`Decisions` as numpy arrays (float64;
    source int64; box and sigma2 in the source stream's pixels), for the evaluation's array metrics."""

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
        return says_uav(torch.from_numpy(self.belief)).numpy()

    @functools.cached_property
    def projected(self) -> np.ndarray:
        """float64[N, 2]: the projected probability P = b + u / K of the method's opinion."""
        opinion = Opinion(torch.from_numpy(self.belief), torch.from_numpy(self.uncertainty))
        return opinion.projected().numpy()

    def emitted(self, theta: float) -> np.ndarray:
        """bool[N]: the output gate (:meth:`Decisions.emitted`)."""
        arrays = ("belief", "uncertainty", "gate_signal", "score", "source", "box", "sigma2")
        decisions = Decisions(self.modalities, *(torch.from_numpy(getattr(self, a)) for a in arrays))
        return decisions.emitted(theta).numpy()


def apply_method(method: Method, paired: PairedFrames, *, gate: GateFn | None = None) -> MethodOutput:
    """:func:`decide` on all paired frames; ``gate`` is required for ``gated``."""
    streams = {m: StreamOutputs.of(s) for m, s in paired.streams.items()}
    d = decide(method, streams, gate=gate)
    arrays = {name: getattr(d, name).numpy() for name in Decisions._fields if name != "modalities"}
    return MethodOutput(method=method.name, modalities=d.modalities, **arrays)
