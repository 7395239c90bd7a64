"""One evaluation job: a method on a seed's val and test records → metrics, curves and tables.

θ_cls is calibrated on val (``theta="auto"``: the grid of :data:`THETA_GRID`, best Acc) or fixed, and
the same θ is applied unchanged on test. The result is what an MLflow evaluation run logs (see
``uavfuse.pipeline.tracking``): scalar metrics keyed ``<split>/<name>``, and per split the
sparsification curve, reliability data, θ-sweep curve (val), attribute breakdown and, for single
streams, the size-stratified σ̂² table and σ̂² samples by outcome.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from uavfuse.errors import ConfigError
from uavfuse.metrics import sparsification, top_label_calibration
from uavfuse.pipeline.analysis import (
    attribute_breakdown,
    conflict_taxonomy,
    sigma2_by_outcome,
    size_stratified_sigma2,
)
from uavfuse.pipeline.evaluation import THETA_GRID, calibrate_theta, score_candidates, split_metrics
from uavfuse.pipeline.methods import STREAM_METHODS, GateFn, apply_method
from uavfuse.pipeline.paired import PairedFrames

SPLITS = ("val", "test")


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
    projected = out.belief + out.uncertainty[:, None] / 2
    c = top_label_calibration(projected, np.where(scored.present, 0, 1))
    return pd.DataFrame(
        {
            "bin_lo": c.bin_edges[:-1],
            "bin_hi": c.bin_edges[1:],
            "confidence": c.bin_confidence,
            "accuracy": c.bin_accuracy,
            "count": c.bin_count,
        }
    )


def evaluate_method(
    splits: Mapping[str, PairedFrames],
    method: str,
    *,
    lam: float = 1.0,
    encoding: str = "vacuous",
    theta: str | float = "auto",
    gate: GateFn | None = None,
    acc_variant: str = "antiuav",
) -> Evaluation:
    """Evaluate ``method`` on ``splits`` (must hold ``val``; ``test`` when present)."""
    if "val" not in splits:
        raise ConfigError(f"evaluation needs the val split (to calibrate θ_cls); got {sorted(splits)}")
    result = Evaluation()
    outputs = {s: apply_method(method, p, lam=lam, encoding=encoding, gate=gate) for s, p in splits.items()}
    scored = {s: score_candidates(outputs[s], splits[s]) for s in splits}
    if theta == "auto":
        theta_value, curve = calibrate_theta(outputs["val"], scored["val"], splits["val"], acc_variant)
        result.tables["curves/theta_sweep_val"] = pd.DataFrame({"theta": THETA_GRID, "acc": curve})
    else:
        theta_value = float(theta)
        if not 0.0 < theta_value <= 1.0:
            raise ConfigError(f"theta_cls must be 'auto' or a number in (0, 1], got {theta!r}")
    for split, paired in splits.items():
        out, sc = outputs[split], scored[split]
        metrics = split_metrics(out, sc, paired, theta_value, acc_variant)
        metrics.update(conflict_taxonomy(paired, encoding))
        result.metrics.update({f"{split}/{k}": v for k, v in metrics.items()})
        result.tables[f"curves/sparsification_{split}"] = _sparsification_table(out, sc, theta_value)
        result.tables[f"curves/reliability_{split}"] = _reliability_table(out, sc)
        attributes = attribute_breakdown(out, sc, paired, theta_value, acc_variant)
        if attributes is None:
            result.has_attributes = False
        else:
            result.tables[f"tables/attributes_{split}"] = attributes
        if method in STREAM_METHODS:
            modality = STREAM_METHODS[method]
            result.tables[f"tables/sigma2_size_{split}"] = size_stratified_sigma2(paired, modality)
            samples = sigma2_by_outcome(paired, modality)
            result.tables[f"curves/sigma2_{split}"] = pd.concat(
                [pd.DataFrame({"sigma2": v, "outcome": k}) for k, v in samples.items()], ignore_index=True
            )
    return result
