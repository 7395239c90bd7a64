"""Metrics of every method on one condition's paired frames, with θ_cls calibrated on clean val.

A *setting* is one :class:`~uavfuse.fusion.methods.Method` (method, λ, encoding) of
:func:`uavfuse.workflow.evaluations.expand_jobs` (λ varies for DBF and DBF-doc only). Its θ_cls is
calibrated once per seed on the clean val split (the main job's rule,
:func:`uavfuse.evaluation.scoring.calibrate_theta`) and applied unchanged under every corruption; the
second arm's θ_cls (``theta_cls_condition``) is calibrated by the same rule on the val split under the
condition scored, and ``acc_condition_theta`` is Acc at it (``theta_cls``: the clean one).
Per condition and setting (:func:`condition_rows`) the metrics are those of the evaluation
(:func:`uavfuse.evaluation.scoring.split_metrics`: ``acc``, ``ap50``, ``miou``, ``ece``; ``common_acc``, Acc
on the common ground truth of both streams' labels (as :func:`~uavfuse.evaluation.scoring.common_metrics`
scores it), the same set of frames and labels for every method; and u as a
failure signal: ``auroc_cls``, the AUROC of u for a wrong presence decision, ``auroc_fail_u`` for a
reported box with IoU < 0.5, ``aurc_u`` the area under the risk–coverage curve of u over the reported
boxes, risk = IoU < 0.5) plus

- ``conflict_p99``: the 99th percentile of the inter-stream conflict C between the visible and the
  infrared opinion under the setting's encoding, over the frames where both streams detect (NaN when
  there are none), and ``conflict_max`` over all frames;
- ``u_fused_median``: the median over all frames of the uncertainty the method decides with (the
  fused u; a single stream's own u; DMS the selected stream's).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from uavfuse.evaluation.scoring import (
    FAILURE_IOU,
    acc_per_sequence,
    method_output,
    score_candidates,
    split_metrics,
)
from uavfuse.fusion.methods import FUSION_ORDER, GateFn, Method, MethodOutput
from uavfuse.records.paired import PairedFrames
from uavfuse.workflow.evaluations import expand_jobs

METRICS = (
    "acc",
    "ap50",
    "miou",
    "common_acc",
    "ece",
    "auroc_cls",
    "auroc_fail_u",
    "aurc_u",
    "conflict_p99",
    "conflict_max",
    "u_fused_median",
)
CONDITION_THETA_METRICS = ("acc_condition_theta", "theta_cls", "theta_cls_condition")


def settings(methods: Sequence[str], encodings: Sequence[str], lambdas: Sequence[float]) -> list[Method]:
    """Every setting of these axes (λ for DBF / DBF-doc only; the others at λ = 1)."""
    return [job.method for job in expand_jobs([0], methods, lambdas, encodings, ["auto"])]


def both_detect(paired: PairedFrames) -> np.ndarray:
    """bool [N]: the frames where the visible and the infrared stream both detect."""
    return np.logical_and(*(paired.stream(m).detected for m in FUSION_ORDER))


def decision_correct(out: MethodOutput, paired: PairedFrames, theta: float) -> np.ndarray:
    """bool [N]: the frame's decision is right — a present target reported with IoU ≥ 0.5, or an
    absent one not reported."""
    scored = score_candidates(out, paired)
    emitted = out.emitted(theta)
    return np.where(scored.present, emitted & (scored.iou >= FAILURE_IOU), ~emitted)


def condition_rows(
    paired: PairedFrames,
    thetas: Mapping[Method, float],
    gates: Mapping[str, GateFn],
    acc_variant: str,
    conflicts: Mapping[str, np.ndarray],
    condition_thetas: Mapping[Method, float] | None = None,
) -> tuple[list[dict[str, object]], pd.DataFrame]:
    """One row per (setting, metric of :data:`METRICS`, and of :data:`CONDITION_THETA_METRICS` when
    ``condition_thetas`` are given): ``method, encoding, lambda, metric, value``; and each setting's Acc
    per sequence (``method, encoding, lambda, sequence, acc, common_acc`` and ``acc_condition_theta``; the
    rows' values are their means). ``conflicts[encoding]`` is :func:`stream_conflict` of ``paired`` under
    each setting's encoding."""
    both = both_detect(paired)
    pair_metrics = {
        encoding: {
            "conflict_p99": float(np.percentile(c[both], 99)) if both.any() else float("nan"),
            "conflict_max": float(c.max()),
        }
        for encoding, c in conflicts.items()
    }
    rows, sequences = [], []
    for setting, theta in thetas.items():
        out = method_output(paired, setting, gates)
        scored = score_candidates(out, paired)
        common = score_candidates(out, paired, FUSION_ORDER)
        per_sequence = {
            "acc": acc_per_sequence(out, scored, paired, theta, acc_variant),
            "common_acc": acc_per_sequence(out, common, paired, theta, acc_variant),
        }
        metrics = split_metrics(out, scored, paired, theta, acc_variant)
        metrics.update(pair_metrics[setting.encoding], u_fused_median=float(np.median(out.uncertainty)))
        metrics["common_acc"] = float(np.nanmean(per_sequence["common_acc"]))
        names = METRICS
        if condition_thetas is not None:
            theta_c = condition_thetas[setting]
            per_sequence["acc_condition_theta"] = acc_per_sequence(out, scored, paired, theta_c, acc_variant)
            metrics.update(
                acc_condition_theta=float(np.nanmean(per_sequence["acc_condition_theta"])),
                theta_cls=theta,
                theta_cls_condition=theta_c,
            )
            names = METRICS + CONDITION_THETA_METRICS
        head = {"method": setting.name, "encoding": setting.encoding, "lambda": setting.lam}
        rows += [{**head, "metric": name, "value": float(metrics[name])} for name in names]
        sequences.append(pd.DataFrame({**head, "sequence": list(paired.sequences), **per_sequence}))
    return rows, pd.concat(sequences, ignore_index=True)
