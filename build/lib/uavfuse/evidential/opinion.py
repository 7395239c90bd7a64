"""Subjective-logic opinions over K classes, batched over any leading shape.

An opinion is a belief vector ``b`` of shape ``[..., K]`` and an uncertainty ``u`` of shape ``[...]``
with ``b >= 0``, ``u >= 0`` and ``sum_k b_k + u = 1``. Class order is ``[uav, background]`` (K = 2) in
uavfuse, but nothing here depends on K = 2. The base rate is uniform (``a_k = 1/K``), so the projected
probability is ``P = b + u / K``.

An :class:`Opinion` is two tensors, not per-frame objects, so one instance holds a whole split
(10^6 frames) and every operation is a handful of vectorised tensor ops. The public constructor
validates (a few reductions); internal code builds results with :meth:`Opinion._trusted`, which skips
validation.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

# Tolerance on |sum b + u - 1| and on negative masses, per dtype. float64 keeps 1e-6; float32
# arithmetic (e.g. b = e / S for S ~ 1e7) drifts by a few ulps of 1, so 1e-5; half types keep 1e-2.
_MASS_TOLERANCE = {
    torch.float64: 1e-6,
    torch.float32: 1e-5,
    torch.float16: 1e-2,
    torch.bfloat16: 1e-2,
}


def mass_tolerance(dtype: torch.dtype) -> float:
    """Tolerance used when validating an opinion of this floating dtype (see module docs)."""
    if dtype not in _MASS_TOLERANCE:
        raise ValueError(f"opinion tensors must be floating point (float16/bfloat16/32/64), got {dtype}")
    return _MASS_TOLERANCE[dtype]


class Opinion:
    """Batched opinion ``(belief [..., K], uncertainty [...])``; immutable by convention.

    ``Opinion(belief, uncertainty)`` raises ``ValueError`` for: non-tensor or non-floating inputs,
    dtype/device mismatch, ``belief.shape[:-1] != uncertainty.shape``, NaN/inf, a mass below
    ``-tol`` or ``|sum b + u - 1| > tol``, with ``tol = mass_tolerance(dtype)`` (1e-6 for float64,
    1e-5 for float32, 1e-2 for float16/bfloat16). Validation costs a few reductions and one
    host sync; results of the operators in this package are built without it.
    """

    __slots__ = ("_belief", "_uncertainty")

    def __init__(self, belief: Tensor, uncertainty: Tensor) -> None:
        _validate(belief, uncertainty)
        self._belief = belief
        self._uncertainty = uncertainty

    @classmethod
    def _trusted(cls, belief: Tensor, uncertainty: Tensor) -> Opinion:
        """Build without validation: for results of operators that preserve validity."""
        out = object.__new__(cls)
        out._belief = belief
        out._uncertainty = uncertainty
        return out

    @classmethod
    def from_evidence(cls, evidence: Tensor) -> Opinion:
        """Opinion of the Dirichlet ``alpha = e + 1``: ``b = e / S``, ``u = K / S``, ``S = sum alpha``.

        ``evidence``: ``[..., K]``, finite and ``>= 0`` (ReLU or softplus output), floating point;
        the result has its dtype and device. Raises ``ValueError`` otherwise.
        """
        if not isinstance(evidence, Tensor) or not evidence.is_floating_point():
            raise ValueError(f"evidence must be a floating-point tensor, got {_describe(evidence)}")
        if evidence.ndim < 1 or evidence.shape[-1] < 1:
            raise ValueError(f"evidence must have shape [..., K] with K >= 1, got {tuple(evidence.shape)}")
        if not bool(torch.isfinite(evidence).all()):
            raise ValueError("evidence contains NaN or inf")
        if bool((evidence < 0).any()):
            raise ValueError(f"evidence must be >= 0, got a minimum of {evidence.min().item():.6g}")
        num_classes = evidence.shape[-1]
        strength = evidence.sum(dim=-1) + num_classes
        return cls._trusted(evidence / strength.unsqueeze(-1), num_classes / strength)

    @classmethod
    def vacuous(
        cls,
        *batch_shape: int | tuple[int, ...] | torch.Size,
        num_classes: int = 2,
        dtype: torch.dtype | None = None,
        device: torch.device | str | None = None,
    ) -> Opinion:
        """Total ignorance ``b = 0``, ``u = 1`` of the given batch shape (ints or one tuple)."""
        if len(batch_shape) == 1 and isinstance(batch_shape[0], tuple | list | torch.Size):
            batch_shape = tuple(batch_shape[0])
        if num_classes < 1:
            raise ValueError(f"num_classes must be >= 1, got {num_classes}")
        shape = tuple(int(n) for n in batch_shape)
        belief = torch.zeros(*shape, num_classes, dtype=dtype, device=device)
        return cls._trusted(belief, torch.ones(shape, dtype=belief.dtype, device=belief.device))

    @property
    def belief(self) -> Tensor:
        """Belief masses ``[..., K]``."""
        return self._belief

    @property
    def uncertainty(self) -> Tensor:
        """Uncertainty mass ``[...]``."""
        return self._uncertainty

    @property
    def num_classes(self) -> int:
        return self._belief.shape[-1]

    @property
    def batch_shape(self) -> torch.Size:
        return self._uncertainty.shape

    @property
    def dtype(self) -> torch.dtype:
        return self._belief.dtype

    @property
    def device(self) -> torch.device:
        return self._belief.device

    def projected(self) -> Tensor:
        """Projected probability ``b + u / K`` (uniform base rate), ``[..., K]``; equals ``alpha / S``."""
        return self._belief + self._uncertainty.unsqueeze(-1) / self.num_classes

    def to(self, *args: Any, **kwargs: Any) -> Opinion:
        """``Tensor.to`` applied to both tensors (dtype and/or device)."""
        return Opinion._trusted(self._belief.to(*args, **kwargs), self._uncertainty.to(*args, **kwargs))

    def __getitem__(self, index: Any) -> Opinion:
        """Index the batch dimensions (ints, slices, masks, index tensors); the class axis is kept."""
        if not isinstance(index, tuple):
            index = (index,)
        return Opinion._trusted(self._belief[(*index, slice(None))], self._uncertainty[index])

    def __repr__(self) -> str:
        return (
            f"Opinion(batch_shape={tuple(self.batch_shape)}, num_classes={self.num_classes}, "
            f"dtype={self.dtype}, device={self.device})"
        )


def _describe(value: object) -> str:
    if isinstance(value, Tensor):
        return f"tensor of dtype {value.dtype}"
    return type(value).__name__


def _validate(belief: Tensor, uncertainty: Tensor) -> None:
    for name, value in (("belief", belief), ("uncertainty", uncertainty)):
        if not isinstance(value, Tensor) or not value.is_floating_point():
            raise ValueError(f"opinion {name} must be a floating-point tensor, got {_describe(value)}")
    if belief.dtype != uncertainty.dtype or belief.device != uncertainty.device:
        raise ValueError(
            f"opinion belief ({belief.dtype}, {belief.device}) and uncertainty "
            f"({uncertainty.dtype}, {uncertainty.device}) must share dtype and device"
        )
    if belief.ndim < 1 or belief.shape[-1] < 1:
        raise ValueError(f"opinion belief must have shape [..., K] with K >= 1, got {tuple(belief.shape)}")
    if belief.shape[:-1] != uncertainty.shape:
        raise ValueError(
            f"opinion shape mismatch: belief {tuple(belief.shape)} needs uncertainty of shape "
            f"{tuple(belief.shape[:-1])}, got {tuple(uncertainty.shape)}"
        )
    tol = mass_tolerance(belief.dtype)
    with torch.no_grad():
        if not (bool(torch.isfinite(belief).all()) and bool(torch.isfinite(uncertainty).all())):
            raise ValueError("opinion contains NaN or inf")
        lowest = torch.minimum(belief.amin(dim=-1), uncertainty)
        if lowest.numel() and float(lowest.min()) < -tol:
            raise ValueError(
                f"opinion has negative mass (minimum {float(lowest.min()):.6g}, tolerance {tol})"
            )
        error = (belief.sum(dim=-1) + uncertainty - 1).abs()
        if error.numel() and float(error.max()) > tol:
            raise ValueError(
                f"opinion masses must sum to 1: max |sum b + u - 1| = {float(error.max()):.3g} "
                f"exceeds the {belief.dtype} tolerance {tol}"
            )
