"""Training losses of DESIGN.md §3: the EDL loss (three data terms + KL) and the Gaussian box NLL.

Numerics: the EDL terms are evaluated in float64 whatever the input dtype (they are per anchor on
``[N, K]``, so the cost is negligible), because lnΓ and ψ differences at large evidence cancel
catastrophically in float32 (at e = 1e12 the KL would come out 0 instead of ≈ 26.6; in float64 it is
within 1.3e-4 relative there, within 1e-9 up to e = 1e6). Results are
returned in the input dtype, or float32 for float16/bfloat16 inputs. The Gaussian NLL is evaluated in
(at least) float32, as DESIGN requires. Both run with autocast disabled.

Reductions (``"mean"`` | ``"sum"`` | ``"none"``) act over the leading (sample/box) axes; the mean of
an empty batch is 0 (still attached to the graph), so a batch without positive anchors adds nothing.

Written here: torch has no EDL loss, and ``torch.nn.functional.gaussian_nll_loss`` takes a variance
(not log σ²), clamps it with an epsilon and averages over coordinates instead of summing them.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

EDL_FORMS = ("log", "digamma", "mse")
REDUCTIONS = ("mean", "sum", "none")


def edl_loss(
    evidence: Tensor,
    target: Tensor,
    *,
    kl_weight: float,
    form: str = "log",
    reduction: str = "mean",
) -> Tensor:
    """Evidential loss ``data(form) + kl_weight * KL[Dir(α̃) || Dir(1)]`` per sample, then reduced.

    ``evidence``: ``[N, K]`` floating, finite, ``>= 0``; ``target``: ``[N]`` integer class indices in
    ``[0, K)``. With ``α = e + 1``, ``S = sum α`` and one-hot ``y``:
    ``log``: ``sum_k y_k (log S - log α_k)`` (the study's equation); ``digamma``:
    ``sum_k y_k (ψ(S) - ψ(α_k))``; ``mse`` (Sensoy et al. 2018, eq. 5):
    ``sum_k (y_k - p_k)^2 + p_k (1 - p_k) / (S + 1)``, ``p = α / S``. The KL uses
    ``α̃ = y + (1 - y) α`` (:func:`dirichlet_kl_to_uniform`). Default reduction: mean over N.
    Raises ``ValueError`` on bad shapes, dtypes, options, targets or evidence (one host sync).
    """
    if form not in EDL_FORMS:
        raise ValueError(f"unknown EDL loss form {form!r}; expected one of {EDL_FORMS}")
    _check_reduction(reduction)
    if isinstance(kl_weight, bool) or not isinstance(kl_weight, int | float) or not math.isfinite(kl_weight):
        raise ValueError(f"kl_weight must be a finite number >= 0, got {kl_weight!r}")
    if kl_weight < 0:
        raise ValueError(f"kl_weight must be a finite number >= 0, got {kl_weight!r}")
    if not isinstance(evidence, Tensor) or not evidence.is_floating_point() or evidence.ndim != 2:
        raise ValueError(f"evidence must be a floating tensor [N, K], got {_describe(evidence)}")
    num_classes = evidence.shape[1]
    if num_classes < 2:
        raise ValueError(f"evidence needs K >= 2 classes, got shape {tuple(evidence.shape)}")
    if (
        not isinstance(target, Tensor)
        or target.dtype.is_floating_point
        or target.dtype.is_complex
        or target.dtype == torch.bool
        or target.shape != evidence.shape[:1]
    ):
        raise ValueError(
            f"target must be an integer class-index tensor [N] = [{evidence.shape[0]}], "
            f"got {_describe(target)}"
        )
    bad_target, bad_evidence = torch.stack(
        (
            (target < 0).any() | (target >= num_classes).any(),
            (~torch.isfinite(evidence) | (evidence < 0)).any(),
        )
    ).tolist()
    if bad_target:
        raise ValueError(
            f"target class indices must lie in [0, {num_classes}), got {target.min()}..{target.max()}"
        )
    if bad_evidence:
        raise ValueError("evidence must be finite and >= 0 (ReLU/softplus output)")

    out_dtype = _at_least_float32(evidence.dtype)
    with torch.autocast(device_type=evidence.device.type, enabled=False):
        alpha = evidence.to(torch.float64) + 1
        onehot = torch.arange(num_classes, device=evidence.device) == target.unsqueeze(-1)
        y = onehot.to(torch.float64)
        strength = alpha.sum(dim=-1)
        if form == "log":
            # log S - log α_y = log1p(sum_{k != y} α_k / α_y): no cancellation when α_y dominates.
            alpha_true = (y * alpha).sum(dim=-1)
            data = torch.log1p(((1 - y) * alpha).sum(dim=-1) / alpha_true)
        elif form == "digamma":
            data = (y * (torch.digamma(strength).unsqueeze(-1) - torch.digamma(alpha))).sum(dim=-1)
        else:
            p = alpha / strength.unsqueeze(-1)
            data = ((y - p) ** 2 + p * (1 - p) / (strength + 1).unsqueeze(-1)).sum(dim=-1)
        per_sample = data + kl_weight * _dirichlet_kl_to_uniform(y + (1 - y) * alpha)
    return _reduce(per_sample, reduction).to(out_dtype)


def dirichlet_kl_to_uniform(alpha: Tensor) -> Tensor:
    """``KL[Dir(α) || Dir(1)]`` over the last axis, ``[..., K] -> [...]``, for ``α > 0``.

    ``lnΓ(Σα) - lnΓ(K) - Σ lnΓ(α_k) + Σ (α_k - 1)(ψ(α_k) - ψ(Σα))``; zero iff ``α = 1``. In the EDL
    loss ``α`` is ``α̃ = y + (1 - y) α``. Evaluated in float64, returned in the input dtype (float32
    for half types).
    """
    if not isinstance(alpha, Tensor) or not alpha.is_floating_point() or alpha.ndim < 1:
        raise ValueError(f"alpha must be a floating tensor [..., K], got {_describe(alpha)}")
    with torch.autocast(device_type=alpha.device.type, enabled=False):
        kl = _dirichlet_kl_to_uniform(alpha.to(torch.float64))
    return kl.to(_at_least_float32(alpha.dtype))


def gaussian_nll(target: Tensor, mean: Tensor, log_var: Tensor, *, reduction: str = "mean") -> Tensor:
    """He et al. (2019) box NLL ``sum_i (t_i - μ_i)^2 / (2 σ_i^2) + ½ log σ_i^2`` per box.

    ``target``, ``mean``, ``log_var``: equal shapes ``[..., 4]`` (any last-axis size works), with
    ``log_var = log σ²`` as predicted; clamping it (the head uses [-7, 7]) is the caller's job.
    Computed in float32 (float64 stays float64) with autocast off; returns that dtype. Reduction over
    the box axes ``[...]``: ``"mean"`` (default), ``"sum"`` or ``"none"`` (per-box ``[...]``). No
    ``½ log 2π`` constant.
    """
    _check_reduction(reduction)
    tensors = {"target": target, "mean": mean, "log_var": log_var}
    for name, value in tensors.items():
        if not isinstance(value, Tensor) or not value.is_floating_point() or value.ndim < 1:
            raise ValueError(
                f"gaussian_nll {name} must be a floating tensor [..., 4], got {_describe(value)}"
            )
    if not target.shape == mean.shape == log_var.shape:
        raise ValueError(
            f"gaussian_nll shapes differ: target {tuple(target.shape)}, mean {tuple(mean.shape)}, "
            f"log_var {tuple(log_var.shape)}"
        )
    dtype = _at_least_float32(
        torch.promote_types(torch.promote_types(target.dtype, mean.dtype), log_var.dtype)
    )
    with torch.autocast(device_type=target.device.type, enabled=False):
        t, mu, lv = (value.to(dtype) for value in (target, mean, log_var))
        per_box = 0.5 * ((t - mu) ** 2 * torch.exp(-lv) + lv).sum(dim=-1)
        return _reduce(per_box, reduction)


def _dirichlet_kl_to_uniform(alpha: Tensor) -> Tensor:
    strength = alpha.sum(dim=-1)
    # lnΓ(K) with the same routine as lnΓ(Σα), so the KL is exactly 0 at α = 1.
    log_gamma_k = torch.lgamma(alpha.new_tensor(float(alpha.shape[-1])))
    return (
        torch.lgamma(strength)
        - log_gamma_k
        - torch.lgamma(alpha).sum(dim=-1)
        + ((alpha - 1) * (torch.digamma(alpha) - torch.digamma(strength).unsqueeze(-1))).sum(dim=-1)
    )


def _reduce(values: Tensor, reduction: str) -> Tensor:
    if reduction == "none":
        return values
    if reduction == "sum" or values.numel() == 0:
        return values.sum()
    return values.mean()


def _check_reduction(reduction: str) -> None:
    if reduction not in REDUCTIONS:
        raise ValueError(f"unknown reduction {reduction!r}; expected one of {REDUCTIONS}")


def _at_least_float32(dtype: torch.dtype) -> torch.dtype:
    return torch.float64 if dtype == torch.float64 else torch.float32


def _describe(value: object) -> str:
    if isinstance(value, Tensor):
        return f"tensor of dtype {value.dtype} and shape {tuple(value.shape)}"
    return type(value).__name__
