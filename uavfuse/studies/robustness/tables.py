"""The robustness study's tables: seed-level rows → the tidy table, the paired comparison and their views.

- :func:`robustness_table`: ``robustness.csv``, tidy, one row per (corruption, modality, severity,
  split, method, encoding, lambda, metric) with ``mean, std, n`` over seeds (std ddof=1); ``modality`` is
  the corruption's scope (``visible``, ``infrared``, ``both``); severity 0 rows are the clean numbers.
  Its Markdown / LaTeX view shows Acc per method (a block per encoding and corruption, DBF methods at
  one λ) and C's p99.
- :func:`paired_table`: DBF − ABF and DBF-doc − ABF per condition, encoding and λ: the mean of the
  per-seed differences ± std, ``n`` seeds, and ``sign_agree``, the seeds whose difference has the sign
  of the mean (all n when the mean is 0 and every difference is 0).
- :func:`views_table`: the N-view section: ABF and DBF-doc over the two streams and over three views.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from uavfuse.report.layout import DISPLAY, Block, Column, Stat, Table, Text, aggregate, ordered_methods

CONDITION = ["corruption", "modality", "severity", "split"]
SETTING = ["method", "encoding", "lambda"]
TIDY_COLUMNS = [*CONDITION, *SETTING, "metric", "mean", "std", "n"]
COMPARISONS = {"dbf_minus_abf": "dbf", "dbf_doc_minus_abf": "dbf_doc"}
BASELINE = "abf"
VIEW_LAMBDA = 1.0


def robustness_tidy(rows: pd.DataFrame) -> pd.DataFrame:
    """mean, std, n over seeds of the seed-level ``rows`` (columns CONDITION, SETTING, metric, value): one
    row per cell, n counting the seeds with a finite value (a cell undefined on every seed, e.g. C p99
    where no stream pair ever detects, has n = 0 and NaN mean and std)."""
    keys = [*CONDITION, *SETTING, "metric"]
    cells = rows[keys].drop_duplicates()
    agg = cells.merge(aggregate(rows, keys), on=keys, how="left")
    agg["n"] = agg["n"].fillna(0).astype(int)
    return agg[TIDY_COLUMNS].reset_index(drop=True)


def _condition_blocks(tidy: pd.DataFrame, methods: Sequence[str], encoding: str, metric: str):
    view = tidy[(tidy.encoding == encoding) & (tidy["lambda"] == VIEW_LAMBDA)]
    stats = {
        (r.corruption, r.modality, r.severity, r.method, r.metric): Stat(r.mean, r.std, int(r.n))
        for r in view.itertuples(index=False)
    }
    missing = Stat(np.nan, np.nan, 0)
    blocks = []
    for (modality, corruption), rows_of in view.groupby(["modality", "corruption"], sort=False):
        rows = []
        for severity in sorted(rows_of.severity.unique()):
            key = (corruption, modality, severity)
            cells = [stats.get((*key, m, metric), missing) for m in methods]
            c = stats.get((*key, BASELINE, "conflict_p99"), missing)
            rows.append((Text(str(severity)), *cells, Stat(c.mean, c.std, c.n, digits=1, fmt="e")))
        blocks.append(Block(tuple(rows), title=f"{encoding}: {modality} / {corruption}"))
    return tuple(blocks)


def robustness_table(tidy: pd.DataFrame, notes: tuple[str, ...] = ()) -> Table:
    """``robustness.csv`` (all of ``tidy``) with its view: Acc per method, a block per encoding and
    corruption (module docs); ``notes`` go under it (e.g. which frames were scored)."""
    methods = ordered_methods(tidy.method.unique())
    columns = (
        Column("Severity", "Severity", "l"),
        *(Column(DISPLAY[m], DISPLAY[m], group="Acc") for m in methods),
        Column("C p99", r"$C_{p99}$"),
    )
    blocks = tuple(
        b for e in dict.fromkeys(tidy.encoding) for b in _condition_blocks(tidy, methods, e, "acc")
    )
    return Table(
        key="robustness",
        title="Robustness: Acc under each corruption",
        caption=(
            "Acc on the test split under each corruption at severities 0 (clean) to 4, θ_cls calibrated on "
            f"clean val; a block per encoding and corruption, DBF and DBF-doc at λ = {VIEW_LAMBDA:g}; "
            "C p99: the 99th percentile of the inter-stream conflict over frames where both streams "
            "detect. The CSV holds every method, encoding, λ and metric."
        ),
        tidy=tidy,
        columns=columns,
        blocks=blocks,
        notes=notes,
    )


def _sign_agree(diffs: pd.Series) -> int:
    sign = np.sign(diffs.mean())
    return int((np.sign(diffs) == sign).sum())


def paired_tidy(rows: pd.DataFrame) -> pd.DataFrame:
    """Per condition, encoding, λ and metric: each comparison's per-seed differences (module docs)."""
    keys = [*CONDITION, "encoding", "metric", "seed"]
    base = rows[rows.method == BASELINE].set_index(keys)["value"]
    parts = []
    for name, method in COMPARISONS.items():
        other = rows[rows.method == method]
        diff = other.set_index(keys)["value"] - base.reindex(other.set_index(keys).index).to_numpy()
        frame = other[[*keys, "lambda"]].assign(comparison=name, diff=diff.to_numpy())
        parts.append(frame[np.isfinite(frame["diff"])])
    diffs = pd.concat(parts, ignore_index=True)
    group = [*CONDITION, "comparison", "encoding", "lambda", "metric"]
    grouped = diffs.groupby(group, sort=False)["diff"]
    out = grouped.agg(mean="mean", std="std", n="count").reset_index()
    out["sign_agree"] = grouped.apply(_sign_agree).to_numpy()
    return out


def paired_table(paired: pd.DataFrame, metric: str = "acc") -> Table:
    """The paired comparison (all of it in the CSV) with its view: ``metric`` at λ = 1, per encoding."""
    view = paired[(paired.metric == metric) & (paired["lambda"] == VIEW_LAMBDA)]
    encodings = list(dict.fromkeys(view.encoding))
    columns = [Column("Condition", "Condition", "l")]
    for encoding in encodings:
        columns += [
            Column(f"DBF−ABF ({encoding})", f"DBF$-$ABF ({encoding})"),
            Column(f"DBF-doc−ABF ({encoding})", f"DBF-doc$-$ABF ({encoding})"),
        ]
    cell = {
        (r.modality, r.corruption, r.severity, r.encoding, r.comparison): (r.mean, r.std, r.n, r.sign_agree)
        for r in view.itertuples(index=False)
    }
    rows = []
    for modality, corruption, severity in (
        view[["modality", "corruption", "severity"]].drop_duplicates().itertuples(index=False)
    ):
        out = [Text(f"{modality}/{corruption} s{severity}")]
        for encoding in encodings:
            for comparison in COMPARISONS:
                mean, std, n, agree = cell.get(
                    (modality, corruption, severity, encoding, comparison), (np.nan,) * 4
                )
                if not np.isfinite(mean):
                    out.append(Text("—"))
                    continue
                sd = f"{std:.4f}" if n > 1 and np.isfinite(std) else "—"
                out.append(
                    Text(
                        f"{mean:+.4f} ± {sd} ({int(agree)}/{int(n)})",
                        rf"${mean:+.4f} \pm {sd}$ ({int(agree)}/{int(n)})",
                    )
                )
        rows.append(tuple(out))
    return Table(
        key="paired_differences",
        title=f"Paired differences in {metric}: DBF and DBF-doc against ABF",
        caption=(
            f"Per condition: the mean over seeds of the per-seed difference in test {metric} ± std, and "
            "(k/n) the seeds whose difference has the sign of the mean; DBF methods at λ = 1. The CSV "
            "holds every metric and λ."
        ),
        tidy=paired,
        columns=tuple(columns),
        blocks=(Block(tuple(rows)),),
    )


def views_table(rows: pd.DataFrame) -> Table:
    """The N-view section (``rows``: seed-level, with a ``views`` column): Acc, ECE, u_fused median."""
    tidy = aggregate(rows, ["views", "method", "encoding", "lambda", "metric"])
    tidy = tidy[["views", "method", "encoding", "lambda", "metric", "mean", "std", "n"]]
    shown = ("acc", "ece", "u_fused_median")
    stats = {
        (r.views, r.method, r.encoding, r.metric): Stat(r.mean, r.std, int(r.n)) for r in tidy.itertuples()
    }
    body = []
    for views, method, encoding in (
        tidy[["views", "method", "encoding"]].drop_duplicates().itertuples(index=False)
    ):
        body.append(
            (
                Text(views),
                Text(DISPLAY[method]),
                Text(encoding),
                *(stats[(views, method, encoding, m)] for m in shown),
            )
        )
    return Table(
        key="n_views",
        title="N-view fusion: a third view from a corrupted copy of the visible stream",
        caption=(
            "ABF and DBF-doc (λ = 1) on the test split over the two streams and over three views (the "
            "third: the visible detector on its frames under the extra view's corruption), θ_cls "
            "calibrated on val with the same views."
        ),
        tidy=tidy.reset_index(drop=True),
        columns=(
            Column("Views", "Views", "l"),
            Column("Method", "Method", "l"),
            Column("Encoding", "Encoding", "l"),
            Column("Acc", "Acc"),
            Column("ECE", "ECE"),
            Column("median u_fused", r"median $u_{\text{fused}}$"),
        ),
        blocks=(Block(tuple(body)),),
    )
