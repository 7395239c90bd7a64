"""Decisions and metrics of one method on one split (DESIGN.md §3–§4), vectorised over frames.

Ground truth (the study's protocol):

- A single-stream method (``ir``, ``rgb``) is scored against its own modality's labels only: the
  target is present iff that modality marks it present, as the study runs each stream on its own.
- A fused method: present on a paired frame iff present in either modality. An emitted box is scored
  against the GT of the modality it came from (its own pixels); if that modality marks the target
  absent, its IoU is 0.

Both rules are one: present iff present in any modality the method reads (``MethodOutput.modalities``).
The *common* ground truth (:func:`common_metrics`) scores every method, single or fused, on the fused
rule over all the paired streams, so that fused − single is read on one set of frames and labels.
Conventions fixed here:

- AP@0.5 / mAP rank every frame's candidate box (the DMS box, gate or not) by the method's score;
  a candidate on a frame whose source GT is absent is a false positive; the number of GT is the
  number of present frames. AP therefore does not depend on θ_cls.
- mIoU, Acc, AUSE use the boxes the gate emits at θ_cls. AUSE_σ sparsifies 1 − IoU by σ̂² of the
  emitted box over emitted, present frames.
- Presence is decided from the opinion alone (IoU-free): predicted present iff b(uav) > b(bg) and
  the gate signal < θ_cls. ECE (:func:`belief_calibration`) is top-label over the projected
  probability with the predicted class given by the same class condition b(uav) > b(bg), so a tie
  (the vacuous opinion of a frame without detection) predicts background, as presence does; the
  θ gate is not part of ECE (it measures the belief). Classification-failure AUROC ranks u by
  presence misclassification (b(uav) > b(bg) ≠ presence).
- Failure detection: on present frames with a candidate box and b(uav) > b(bg), failure =
  IoU < 0.5; AUROC of u and of σ̂². Risk–coverage (``aurc_u``): AURC of u over the emitted frames at θ,
  risk = IoU < 0.5 (a box on a frame whose source GT is absent has IoU 0).
- θ_cls calibration: the grid {0.05, …, 0.95}; the θ with the highest val Acc wins, ties going to
  the largest θ (the most permissive gate). Gate-eligible frames have a box and b(uav) > b(bg); the
  gate is *active at θ* when it rejects one of them (signal ≥ θ), and *active over the grid* when it
  does so at some θ of the grid, i.e. when the largest signal reaches the grid's smallest θ.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from uavfuse.errors import ConfigError
from uavfuse.fusion.methods import GateFn, Method, MethodOutput, apply_method
from uavfuse.metrics import (
    ACC_VARIANTS,
    COCO_IOU_THRESHOLDS,
    AccCounts,
    CalibrationResult,
    antiuav_acc_counts,
    aurc,
    auroc,
    average_precision_from_iou,
    calibration_from_confidence,
    presence_scores,
    sparsification,
)
from uavfuse.metrics.boxes import iou_xywh
from uavfuse.records.paired import PairedFrames

THETA_GRID = tuple(np.round(np.arange(0.05, 0.951, 0.05), 2))
FAILURE_IOU = 0.5


@dataclass(frozen=True)
class Scored:
    """Per-frame ground truth of a method's output. present bool[N] (in any modality the method
    reads, see module docs); source_present bool[N] (a candidate box whose modality marks the target
    present); iou float64[N] of the candidate box (0 when none or when its modality marks the target
    absent)."""

    present: np.ndarray
    source_present: np.ndarray
    iou: np.ndarray


def score_candidates(out: MethodOutput, paired: PairedFrames, truth: Sequence[str] | None = None) -> Scored:
    """Presence in any of the ``truth`` modalities (default: the method's own, its protocol), and the
    IoU of each frame's candidate box against the GT of the modality it came from."""
    streams = [paired.stream(m) for m in out.modalities]
    present = np.logical_or.reduce([paired.stream(m).gt_exist for m in truth or out.modalities])
    exist = np.stack([s.gt_exist for s in streams], axis=1)
    gt = np.stack([s.gt_box for s in streams], axis=1)
    rows = np.arange(len(out.source))
    pick = np.maximum(out.source, 0)
    source_present = out.has_box & exist[rows, pick]
    iou = np.zeros(len(out.source))
    iou[source_present] = iou_xywh(out.box[source_present], gt[rows, pick][source_present])
    return Scored(present, source_present, iou)


def acc_counts(
    out: MethodOutput, scored: Scored, paired: PairedFrames, theta: float, variant: str
) -> AccCounts:
    """The additive Acc counts of each sequence (:class:`~uavfuse.metrics.AccCounts`) for the boxes
    emitted at ``theta``: counts of successive batches of a stream add up to the whole stream's."""
    emitted = out.emitted(theta)
    return antiuav_acc_counts(
        np.where(emitted, scored.iou, 0.0),
        ~emitted,
        scored.present,
        paired.sequence_id,
        variant=variant,
        num_seqs=len(paired.sequences),
    )


def acc_per_sequence(out: MethodOutput, scored: Scored, paired: PairedFrames, theta: float, variant: str):
    """Acc of each sequence (float64[num_sequences]) for the boxes emitted at ``theta``."""
    return acc_counts(out, scored, paired, theta, variant).acc()


def calibrate_theta(
    out: MethodOutput, scored: Scored, paired: PairedFrames, variant: str
) -> tuple[float, np.ndarray]:
    """The θ of :data:`THETA_GRID` with the highest dataset Acc (ties: the largest θ), and the Acc curve."""
    curve = np.array([np.nanmean(acc_per_sequence(out, scored, paired, t, variant)) for t in THETA_GRID])
    best = len(curve) - 1 - int(np.nanargmax(curve[::-1]))
    return float(THETA_GRID[best]), curve


def method_output(paired: PairedFrames, method: Method, gates: Mapping[str, GateFn]) -> MethodOutput:
    """``method`` on ``paired``; ``gates[encoding]`` is the trained gate the ``gated`` method reads."""
    return apply_method(method, paired, gate=gates.get(method.encoding) if method.name == "gated" else None)


def calibrated_thetas(
    val: PairedFrames, methods: Sequence[Method], gates: Mapping[str, GateFn], variant: str
) -> dict[Method, float]:
    """θ_cls of each method calibrated on the ``val`` frames (:func:`calibrate_theta`: the best Acc over
    the θ grid, ties to the largest θ), as the main study's evaluation does."""
    out = {}
    for method in methods:
        decisions = method_output(val, method, gates)
        out[method] = calibrate_theta(decisions, score_candidates(decisions, val), val, variant)[0]
    return out


def belief_calibration(out: MethodOutput, present: np.ndarray, frames=None) -> CalibrationResult:
    """Top-label calibration of the method's projected probability against ``present`` (bool[N]) on
    ``frames`` (mask or index; default all): the predicted class is uav iff b(uav) > b(bg)."""
    rows = slice(None) if frames is None else frames
    says_uav = out.says_uav[rows]
    projected = out.projected[rows]
    confidence = np.where(says_uav, projected[:, 0], projected[:, 1])
    return calibration_from_confidence(confidence, says_uav == present[rows])


def split_metrics(
    out: MethodOutput, scored: Scored, paired: PairedFrames, theta: float, variant: str = "antiuav"
) -> dict[str, float]:
    """Every scalar metric of the method on these frames at ``theta`` (NaN where undefined)."""
    emitted = out.emitted(theta)
    present = scored.present
    cand = out.has_box
    ap = average_precision_from_iou(
        np.where(scored.source_present, scored.iou, 0.0)[cand],
        out.score[cand],
        int(present.sum()),
        COCO_IOU_THRESHOLDS,
    )
    n_present = int(present.sum())
    emitted_iou = np.where(emitted, scored.iou, 0.0)
    metrics = {
        "ap50": float(ap[0]),
        "map": float(ap.mean()),
        "miou": float(emitted_iou[present].sum() / n_present) if n_present else float("nan"),
        "acc": float(np.nanmean(acc_per_sequence(out, scored, paired, theta, variant))),
    }
    spars_frames = emitted & present
    metrics["ause"] = (
        sparsification(1.0 - scored.iou[spars_frames], out.sigma2[spars_frames]).ause
        if spars_frames.sum() >= 2
        else float("nan")
    )
    predicted = out.says_uav & (out.gate_signal < theta)
    pres = presence_scores(predicted, present)
    metrics.update(
        precision=pres.precision,
        recall=pres.recall,
        specificity=pres.specificity,
        balanced_accuracy=pres.balanced_accuracy,
    )
    metrics["ece"] = belief_calibration(out, present).ece
    metrics["auroc_cls"] = auroc(out.uncertainty, out.says_uav != present)
    eligible = present & cand & out.says_uav
    failure = scored.iou[eligible] < FAILURE_IOU
    metrics["auroc_fail_u"] = auroc(out.uncertainty[eligible], failure)
    metrics["auroc_fail_sigma2"] = auroc(out.sigma2[eligible], failure)
    metrics["aurc_u"] = aurc(out.uncertainty[emitted], scored.iou[emitted] < FAILURE_IOU)
    gate_eligible = cand & out.says_uav
    signal = out.gate_signal[gate_eligible]
    metrics["gate_median_signal"] = float(np.median(signal)) if signal.size else float("nan")
    metrics["gate_max_signal"] = float(signal.max()) if signal.size else float("nan")
    metrics["gate_active"] = float(bool((signal >= theta).any()))
    metrics["gate_active_grid"] = float(bool((signal >= min(THETA_GRID)).any()))
    metrics["theta_cls"] = float(theta)
    return metrics


COMMON_METRICS = ("acc", "ap50", "miou")


def common_metrics(
    out: MethodOutput, common: Scored, paired: PairedFrames, theta: float, variant: str
) -> dict[str, float]:
    """``common_acc``, ``common_ap50``, ``common_miou`` of the method scored on the common ground truth
    (``common``: :func:`score_candidates` with every paired stream as the truth; module docs)."""
    metrics = split_metrics(out, common, paired, theta, variant)
    return {f"common_{k}": metrics[k] for k in COMMON_METRICS}


def check_theta(theta: str | float) -> float | None:
    """None for ``"auto"``, else θ as a float in (0, 1]; ConfigError otherwise."""
    if theta == "auto":
        return None
    try:
        value = float(theta)
    except (TypeError, ValueError):
        value = float("nan")
    if not 0.0 < value <= 1.0:
        raise ConfigError(f"theta_cls must be 'auto' or a number in (0, 1], got {theta!r}")
    return value


def check_acc_variant(variant: str) -> str:
    """``variant`` if it is one of :data:`~uavfuse.metrics.ACC_VARIANTS`; ConfigError otherwise."""
    if variant not in ACC_VARIANTS:
        raise ConfigError(f"acc_variant must be one of {ACC_VARIANTS}, got {variant!r}")
    return variant
