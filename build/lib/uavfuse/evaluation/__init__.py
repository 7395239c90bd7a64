"""Evaluation: score a method's decisions on per-frame records under the study's protocol.

``evaluate_records`` is the public face (a stable API): one split's records of each stream, one
method, a fixed θ_cls → every scalar metric. An evaluation job (:func:`evaluate_method`) calibrates
θ_cls on val and runs the same scoring on every split. The protocol (which ground truth each method
is scored against, AP, Acc, ECE, gate conventions) is stated in :mod:`uavfuse.evaluation.scoring`.
"""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from uavfuse.errors import DatasetError
from uavfuse.evaluation.job import SPLITS, Evaluation, evaluate_method, evaluate_paired
from uavfuse.evaluation.scoring import THETA_GRID
from uavfuse.fusion.methods import GateFn
from uavfuse.records.paired import pair_records
from uavfuse.records.schema import validate_records

__all__ = ["SPLITS", "THETA_GRID", "Evaluation", "evaluate_method", "evaluate_records"]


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
        method,
        lam=lam,
        encoding=encoding,
        theta_cls=theta_cls,
        acc_variant=acc_variant,
        gate=gate,
    )
