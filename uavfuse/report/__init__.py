"""Aggregate a study's MLflow runs into its tables and figures (DESIGN.md §5): mean ± std over seeds,
written as Markdown, CSV and LaTeX under ``reports/<experiment>/`` and logged to the study's run.

The MLflow schema read here (the contract with the evaluation side):

- One experiment per study; a parent run per study invocation (tag ``kind=study``); children carry
  ``mlflow.parentRunId``. The tracking URI is always explicit (e.g. ``sqlite:///<path>/mlflow.db``).
- Eval runs (tag ``kind=eval``; the cell tags ``seed``, ``fusion``, ``lambda``, ``theta_cls``,
  ``encoding``; tags ``acc_variant``, ``dataset``, ``experiment``, ``git_sha``, ``code_version``,
  ``identity``, ``requested_at``; params ``eval.*``, ``inputs.*``; status FINISHED / FAILED): metrics
  ``<split>/<name>`` for split ∈ {val, test} and name ∈ ap50, map, miou, acc, ause, ece, auroc_cls,
  auroc_fail_u, auroc_fail_sigma2, precision, recall, specificity, balanced_accuracy,
  gate_median_signal, gate_max_signal, gate_active, gate_active_grid, theta_cls, fps, share_both,
  share_one, share_neither, max_conflict, max_conflict_both, max_conflict_one, max_conflict_neither.
  Artifacts: ``curves/sparsification_<s>.csv`` (fraction, curve, oracle), ``curves/reliability_<s>.csv``
  (bin_lo, bin_hi, confidence, accuracy, count), ``curves/theta_sweep_val.csv`` (theta, acc),
  ``tables/attributes_<s>.csv`` (index = subset incl. ALL; sequences, frames, acc, ece, rho_u_iou,
  mean_u; absent with tag ``attributes=missing``), on ir / rgb runs ``tables/sigma2_size_<s>.csv``
  (index = bin; size_lo, size_hi, frames, successes, failures, sigma2_success, sigma2_failure, ovl,
  auroc) and ``curves/sigma2_<s>.csv`` (sigma2, outcome).
- An efficiency run (tag ``kind=bench``; tags ``device``, ``input_hw``): metrics ``<m>/params``,
  ``<m>/gflops``, ``<m>/fps_latency``, ``<m>/fps_throughput``, ``dual_single_ratio``,
  ``fusion_time_share``.
"""

from .build import ReportResult, build_report
from .collect import CELL, Selection, StudyRuns, collect_runs, missing_runs, select_runs

__all__ = [
    "CELL",
    "ReportResult",
    "Selection",
    "StudyRuns",
    "build_report",
    "collect_runs",
    "missing_runs",
    "select_runs",
]
