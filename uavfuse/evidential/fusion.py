"""Belief fusion operators of DESIGN.md §3: ``naive``, ``abf``, ``dbf``, ``dbf_doc``.

All operators take opinions of the same batch shape, K, dtype and device, return an :class:`Opinion`
of that shape and dtype, are vectorised over the batch (Python loops run over views only) and are
differentiable. No operator adds an epsilon; edge cases are selected with ``torch.where`` on masks,
and every discarded branch is computed on safe substitutes so it contributes neither NaN values nor
NaN gradients.

Written here rather than taken from a library: no maintained package provides batched, differentiable
subjective-logic fusion with these exact edge-case conventions.

ABF (Jøsang averaging) is evaluated in its harmonic form, obtained by dividing the numerator and
denominator of DESIGN's product form by ``prod_j u_j``::

    b = sum_i (b_i / u_i) / sum_i (1 / u_i),   u = N / sum_i (1 / u_i)

with the weights ``1 / u_i`` rescaled by ``min_j u_j`` (so they lie in (0, 1] and the largest is 1).
This is exact, never overflows or underflows for any positive ``u`` and any N, and is symmetric.
If any ``u_i <= 0`` (dogmatic source), the result is the mean belief of the dogmatic sources and
``u = 0`` (for exactly one dogmatic source this is also the limit of the formula). On that branch the
gradient with respect to the uncertainties is zero.

Powers ``x ** p`` of conflicts/agreements in [0, 1] use ``0 ** p = 0`` with a zero gradient at
``x = 0`` (the true one-sided derivative is infinite there for ``p < 1``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from uavfuse.evidential.opinion import Opinion
from uavfuse.names import BELIEF_FUSION


def fuse(method: str, opinions: Sequence[Opinion], *, lam: float = 1.0) -> Opinion:
    """Fuse per-view opinions with ``method`` in :data:`BELIEF_FUSION`.

    ``naive``: mean of beliefs and of uncertainties, any N >= 1. ``abf``: Jøsang averaging, any
    N >= 1. ``dbf``: the study's conflict-discounted ABF, exactly two views. ``dbf_doc``: DBF as its
    authors define it (pairwise degree-of-conflict agreements), any N >= 1. ``lam`` (> 0, finite) is
    the discount sharpness λ of ``dbf`` and ``dbf_doc``; the other methods ignore it.
    """
    if method not in _OPERATORS:
        raise ValueError(f"unknown fusion method {method!r}; expected one of {BELIEF_FUSION}")
    views = _check_views(opinions)
    lam = _check_lam(lam)
    if method == "dbf" and len(views) != 2:
        raise ValueError(f"fusion method 'dbf' takes exactly two views, got {len(views)}; use 'dbf_doc'")
    return _OPERATORS[method](views, lam)


def conflict(a: Opinion, b: Opinion) -> Tensor:
    """The study's inter-stream conflict ``C = sum_{j != k} a.b_j * b.b_k``, shape ``[...]``.

    Computed as a masked outer product, so it is exact to relative precision (tiny conflicts such as
    1e-9 are not lost to cancellation) and never negative.
    """
    _check_views((a, b))
    outer = a.belief.unsqueeze(-1) * b.belief.unsqueeze(-2)
    same_class = torch.eye(a.num_classes, dtype=torch.bool, device=a.device)
    return outer.masked_fill(same_class, 0).sum(dim=(-2, -1))


def agreement(a: Opinion, b: Opinion, *, lam: float = 1.0) -> Tensor:
    """``dbf_doc`` pairwise agreement ``A = (1 - DC^λ)^(1/λ)``, shape ``[...]``.

    ``DC = PD * CC`` with projected distance ``PD = ½ sum_k |P^a_k - P^b_k|`` and conjunctive
    certainty ``CC = (1 - u_a)(1 - u_b)``; ``1 - u`` is evaluated as ``sum_k b_k`` (equal for a valid
    opinion, more precise when ``u`` is close to 1). ``A = 1`` whenever ``PD = 0``.
    """
    _check_views((a, b))
    lam = _check_lam(lam)
    distance = 0.5 * (a.projected() - b.projected()).abs().sum(dim=-1)
    certainty = a.belief.sum(dim=-1) * b.belief.sum(dim=-1)
    return _discount_factor(distance * certainty, lam)


def _naive(views: Sequence[Opinion], lam: float) -> Opinion:
    belief = torch.stack([v.belief for v in views]).mean(dim=0)
    uncertainty = torch.stack([v.uncertainty for v in views]).mean(dim=0)
    return Opinion._trusted(belief, uncertainty)


def _abf(views: Sequence[Opinion], lam: float) -> Opinion:
    beliefs = torch.stack([v.belief for v in views])  # [N, ..., K]
    uncertainties = torch.stack([v.uncertainty for v in views])  # [N, ...]
    dogmatic = uncertainties <= 0
    any_dogmatic = dogmatic.any(dim=0)

    # Regular branch on safe uncertainties (1 wherever some source is dogmatic).
    safe = torch.where(any_dogmatic, 1, uncertainties)
    scale = safe.amin(dim=0).detach()  # the result is invariant to this scale: detached, gradients stay exact
    weights = scale / safe
    total = weights.sum(dim=0)
    belief = (weights.unsqueeze(-1) * beliefs).sum(dim=0) / total.unsqueeze(-1)
    uncertainty = len(views) * scale / total

    # Dogmatic branch: mean belief of the dogmatic sources, u = 0.
    count = dogmatic.sum(dim=0).to(beliefs.dtype).clamp_min(1)
    dogmatic_belief = (dogmatic.unsqueeze(-1) * beliefs).sum(dim=0) / count.unsqueeze(-1)

    belief = torch.where(any_dogmatic.unsqueeze(-1), dogmatic_belief, belief)
    uncertainty = torch.where(any_dogmatic, 0, uncertainty)
    return Opinion._trusted(belief, uncertainty)


def _dbf(views: Sequence[Opinion], lam: float) -> Opinion:
    first, second = views
    eta = _discount_factor(conflict(first, second), lam)
    return _abf([_discounted(first, eta), _discounted(second, eta)], lam)


def _dbf_doc(views: Sequence[Opinion], lam: float) -> Opinion:
    etas = [torch.ones_like(v.uncertainty) for v in views]
    for i in range(len(views)):
        for j in range(i + 1, len(views)):
            pair = agreement(views[i], views[j], lam=lam)
            etas[i] = etas[i] * pair
            etas[j] = etas[j] * pair
    return _abf([_discounted(v, eta) for v, eta in zip(views, etas, strict=True)], lam)


_OPERATORS: dict[str, Callable[[Sequence[Opinion], float], Opinion]] = {
    "naive": _naive,
    "abf": _abf,
    "dbf": _dbf,
    "dbf_doc": _dbf_doc,
}


def _discounted(view: Opinion, eta: Tensor) -> Opinion:
    """``b' = η b``, ``u' = 1 - η + η u`` (= ``1 - sum b'`` for a valid opinion; exact at η = 1)."""
    return Opinion._trusted(eta.unsqueeze(-1) * view.belief, 1 - eta + eta * view.uncertainty)


def _discount_factor(x: Tensor, lam: float) -> Tensor:
    """``(1 - x^λ)^(1/λ)`` for ``x`` in [0, 1], with NaN-free values and gradients at both ends."""
    return _power(1 - _power(x, lam), 1.0 / lam)


def _power(x: Tensor, exponent: float) -> Tensor:
    """``x ** exponent`` for ``x >= 0``; ``0`` (zero gradient) where ``x <= 0``."""
    positive = x > 0
    return torch.where(positive, torch.where(positive, x, 1).pow(exponent), 0)


def _check_lam(lam: float) -> float:
    if isinstance(lam, bool) or not isinstance(lam, int | float) or not math.isfinite(lam) or lam <= 0:
        raise ValueError(f"fusion lam (λ) must be a finite number > 0, got {lam!r}")
    return float(lam)


def _check_views(opinions: Sequence[Opinion]) -> Sequence[Opinion]:
    if isinstance(opinions, Opinion) or not isinstance(opinions, Sequence):
        raise ValueError(f"fusion expects a sequence of Opinion views, got {type(opinions).__name__}")
    if len(opinions) == 0:
        raise ValueError("fusion needs at least one view, got none")
    for index, view in enumerate(opinions):
        if not isinstance(view, Opinion):
            raise ValueError(f"fusion view {index} is a {type(view).__name__}, not an Opinion")
    first = opinions[0]
    for index, view in enumerate(opinions[1:], start=1):
        if (view.batch_shape, view.num_classes) != (first.batch_shape, first.num_classes):
            raise ValueError(
                f"fusion view {index} has batch shape {tuple(view.batch_shape)} and K={view.num_classes}, "
                f"view 0 has {tuple(first.batch_shape)} and K={first.num_classes}"
            )
        if (view.dtype, view.device) != (first.dtype, first.device):
            raise ValueError(
                f"fusion view {index} is {view.dtype} on {view.device}, "
                f"view 0 is {first.dtype} on {first.device}"
            )
    return opinions
