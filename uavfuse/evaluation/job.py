"""One evaluation job: a method on a seed's val and test records → metrics, curves and tables.

θ_cls is calibrated on val (``theta="auto"``: the grid of :data:`THETA_GRID`, best Acc) or fixed, and
the same θ is applied unchanged on test. The result is what an MLflow evaluation run logs (see
``uavfuse.workflow.mlflow_runs``): scalar metrics keyed ``<split>/<name>``, and per split the
sparsification curve, reliability data, θ-sweep curve (val), attribute breakdown and, for single
streams, the size-stratified σ̂² table and σ̂² samples by outcome.

``<split>/common_acc``, ``common_ap50``, ``common_miou``: the same metrics on the common ground truth
(every method scored on either modality's labels, :func:`~uavfuse.evaluation.scoring.common_metrics`).
Per split, ``tables/per_sequence_<split>`` (Acc, Σ IoU and present frames per sequence, under the
method's own and the common ground truth) and
``tables/candidates_<split>`` (every ranked box: sequence, score, hit at IoU 0.5) are what the statistics
of comparisons (:mod:`uavfuse.evaluation.statistics`) resample.

``<split>/fps`` (when the streams' inference times are given): frames per second of the whole
method, ``1 / (Σ_m t_m + t_fusion)`` with t_m the seconds per frame of stream m's record inference
over the split (decoding, letterbox, forward, post-processing; see ``uavfuse.workflow.inference``) and
t_fusion this job's fusion time per frame (encoding, fusion, DMS, gate signal and score).

:func:`evaluate_records` (``uavfuse.evaluation.evaluate_records``, the stable public face) scores one split's
records at a fixed θ_cls.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evaluation.analyses import (
    attribute_breakdown,
    conflict_taxonomy,
    sigma2_by_outcome,
    size_stratified_sigma2,
)
from uavfuse.evaluation.scoring import (
    THETA_GRID,
    Scored,
    acc_per_sequence,
    belief_calibration,
    calibrate_theta,
    check_acc_variant,
    check_theta,
    common_metrics,
    score_candidates,
    split_metrics,
)
from uavfuse.fusion.methods import GateFn, Method, MethodOutput, apply_method
from uavfuse.metrics import sparsification
from uavfuse.names import STREAM_METHODS
from uavfuse.records.paired import PairedFrames, pair_records
from uavfuse.records.schema import validate_records

CALIBRATION_SPLIT = "val"
AP50_IOU = 0.5


@dataclass
class Evaluation:
    """Everything one (method, λ, encoding, θ mode) evaluation produced, ready to log."""

    metrics: dict[str, float] = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    has_attributes: bool = True


def _sparsification_table(out, scored, theta) -> pd.DataFrame:
    frames = out.emitted(theta) & scored.present
    if frames.sum() < 2:
        return pd.DataFrame(columns=["fraction", "curve", "oracle"])
    s = sparsification(1.0 - scored.iou[frames], out.sigma2[frames])
    return pd.DataFrame({"fraction": s.fractions, "curve": s.curve, "oracle": s.oracle})


def _reliability_table(out, scored) -> pd.DataFrame:
    c = belief_calibration(out, scored.present)
    return pd.DataFrame(
        {
            "bin_lo": c.bin_edges[:-1],
            "bin_hi": c.bin_edges[1:],
            "confidence": c.bin_confidence,
            "accuracy": c.bin_accuracy,
            "count": c.bin_count,
        }
    )


def _per_sequence_table(
    out, truths: Mapping[str, Scored], paired: PairedFrames, theta, variant
) -> pd.DataFrame:
    """Per sequence and ground truth (``truths``: column prefix → scored frames): ``<prefix>acc`` (the
    split's Acc is their mean), ``<prefix>iou_sum`` (Σ IoU of the emitted boxes over present frames) and
    ``<prefix>present`` (present frames; the split's mIoU is Σ iou_sum / Σ present)."""
    n = len(paired.sequences)
    table = {"sequence": list(paired.sequences)}
    for prefix, scored in truths.items():
        present = scored.present
        emitted_iou = np.where(out.emitted(theta), scored.iou, 0.0)
        seq = paired.sequence_id[present]
        table[f"{prefix}acc"] = acc_per_sequence(out, scored, paired, theta, variant)
        table[f"{prefix}iou_sum"] = np.bincount(seq, weights=emitted_iou[present], minlength=n)
        table[f"{prefix}present"] = np.bincount(seq, minlength=n)
    return pd.DataFrame(table)


def _candidates_table(out, scored, paired: PairedFrames) -> pd.DataFrame:
    """The frames AP ranks, in frame order: ``sequence``, ``score`` and ``hit`` (IoU ≥ 0.5 with the GT of
    the box's modality), so AP@0.5 can be recomputed on resampled sequences."""
    cand = out.has_box
    iou = np.where(scored.source_present, scored.iou, 0.0)[cand]
    return pd.DataFrame(
        {
            "sequence": np.asarray(paired.sequences, dtype=object)[paired.sequence_id[cand]],
            "score": out.score[cand],
            "hit": iou >= AP50_IOU,
        }
    )


def _fps(out: MethodOutput, fusion_seconds: float, stream_seconds: Mapping[str, float]) -> float:
    per_frame = sum(stream_seconds[m] for m in out.modalities) + fusion_seconds / max(len(out.source), 1)
    return 1.0 / per_frame if per_frame > 0 else float("nan")


def evaluate_method(
    splits: Mapping[str, PairedFrames],
    method: Method,
    *,
    theta: str | float = "auto",
    gate: GateFn | None = None,
    acc_variant: str = "antiuav",
    stream_seconds: Mapping[str, Mapping[str, float]] | None = None,
    clock: Callable[[], float] = time.perf_counter,
) -> Evaluation:
    """Evaluate ``method`` on ``splits`` (must hold ``val``; ``test`` when present).
    ``stream_seconds[split][modality]``: seconds per frame of that stream's inference (for ``fps``);
    ``clock``: seconds, read before and after each split's fusion (the fusion time of ``fps``)."""
    if CALIBRATION_SPLIT not in splits:
        raise ConfigError(f"evaluation needs the val split (to calibrate θ_cls); got {sorted(splits)}")
    theta_value = check_theta(theta)
    check_acc_variant(acc_variant)
    result = Evaluation()
    outputs, fusion_seconds = {}, {}
    for split, paired in splits.items():
        started = clock()
        outputs[split] = apply_method(method, paired, gate=gate)
        fusion_seconds[split] = clock() - started
    scored = {s: score_candidates(outputs[s], splits[s]) for s in splits}
    if theta_value is None:
        val = CALIBRATION_SPLIT
        theta_value, curve = calibrate_theta(outputs[val], scored[val], splits[val], acc_variant)
        result.tables["curves/theta_sweep_val"] = pd.DataFrame({"theta": THETA_GRID, "acc": curve})
    for split, paired in splits.items():
        out, sc = outputs[split], scored[split]
        metrics = split_metrics(out, sc, paired, theta_value, acc_variant)
        common = score_candidates(out, paired, tuple(paired.streams))
        metrics.update(common_metrics(out, common, paired, theta_value, acc_variant))
        metrics.update(conflict_taxonomy(paired, method.encoding))
        if stream_seconds is not None and split in stream_seconds:
            metrics["fps"] = _fps(out, fusion_seconds[split], stream_seconds[split])
        result.metrics.update({f"{split}/{k}": v for k, v in metrics.items()})
        result.tables[f"tables/per_sequence_{split}"] = _per_sequence_table(
            out, {"": sc, "common_": common}, paired, theta_value, acc_variant
        )
        result.tables[f"tables/candidates_{split}"] = _candidates_table(out, sc, paired)
        result.tables[f"curves/sparsification_{split}"] = _sparsification_table(out, sc, theta_value)
        result.tables[f"curves/reliability_{split}"] = _reliability_table(out, sc)
        attributes = attribute_breakdown(out, sc, paired, theta_value, acc_variant)
        if attributes is None:
            result.has_attributes = False
        else:
            result.tables[f"tables/attributes_{split}"] = attributes
        if method.name in STREAM_METHODS:
            modality = STREAM_METHODS[method.name]
            result.tables[f"tables/sigma2_size_{split}"] = size_stratified_sigma2(paired, modality)
            samples = sigma2_by_outcome(paired, modality)
            result.tables[f"curves/sigma2_{split}"] = pd.concat(
                [pd.DataFrame({"sigma2": v, "outcome": k}) for k, v in samples.items()], ignore_index=True
            )
    return result


def evaluate_paired(
    paired: PairedFrames,
    method: Method,
    *,
    theta_cls: float,
    acc_variant: str = "antiuav",
    gate: GateFn | None = None,
) -> dict[str, float]:
    """The scalar metrics of ``method`` on one split's paired frames at a fixed θ_cls (the same
    functions an evaluation job calls per split)."""
    theta = check_theta(theta_cls)
    if theta is None:
        raise ConfigError("theta_cls must be a number in (0, 1] here; calibration needs the val split")
    check_acc_variant(acc_variant)
    out = apply_method(method, paired, gate=gate)
    return split_metrics(out, score_candidates(out, paired), paired, theta, acc_variant)


def evaluate_records(
    records: Mapping[str, pd.DataFrame],
    method: str,
    *,
    lam: float = 1.0,
    encoding: str = "vacuous",
    theta_cls: float,
    acc_variant: str = "antiuav",
    gate: GateFn | None = None,
) -> dict[str, float]:
    """Metrics of ``method`` on one split: ``records`` maps a modality name (``"visible"``,
    ``"infrared"``, …) to that stream's per-frame records (the schema of
    ``uavfuse.records.schema``). Returns at least ``ap50, map, miou, acc, precision, recall,
    specificity, balanced_accuracy, ece`` (NaN where undefined). A record frame that breaks the
    schema raises DatasetError naming its modality; a bad setting raises ConfigError."""
    if not isinstance(records, Mapping) or not records:
        raise DatasetError("evaluate_records needs a mapping {modality: records DataFrame} of at least one")
    for modality, frame in records.items():
        if not isinstance(frame, pd.DataFrame):
            raise DatasetError(f"records[{modality!r}] is a {type(frame).__name__}, not a pandas DataFrame")
    checked = {m: validate_records(frame, f"records[{m!r}]") for m, frame in records.items()}
    return evaluate_paired(
        pair_records(checked),
        Method(method, lam, encoding),
        theta_cls=theta_cls,
        acc_variant=acc_variant,
        gate=gate,
    )
