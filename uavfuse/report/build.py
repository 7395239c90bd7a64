"""``build_report``: one study's MLflow runs → ``reports/<experiment>/`` and the study's parent run.

Layout of the output folder::

    report.md            every table, figure links, the missing/failed and superseded-run sections
    missing_runs.csv     expected-but-absent and not-FINISHED runs (collect.missing_runs)
    superseded_runs.csv  FINISHED runs not counted: their table cell has a more recently requested run
    vs_study.{md,csv}    the study's headline numbers beside ours (same metric, split and method)
    per_sequence.csv     every counted run's per-sequence Acc, mIoU and present frames (report.differences)
    tables/<key>.{csv,md,tex}
    figures/<name>.png

The folder is built under a temporary name beside ``out_dir`` and renamed into place (an existing
report is replaced only once the new one is complete), then logged with ``log_artifacts`` under
``report/`` of the newest ``kind=study`` run of the experiment, if there is one.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import mlflow
import pandas as pd

from uavfuse.evaluation.statistics import StatsConfig
from uavfuse.staging import staged_dir

from . import figures as fig
from . import tables as tab
from .collect import CELL as CELL_COLUMNS
from .collect import (
    DEFAULT_ENCODING,
    DEFAULT_LAMBDA,
    DEFAULT_THETA,
    StudyRuns,
    canonical,
    collect_runs,
    fetch_csvs,
    missing_runs,
    select_runs,
    stack_csvs,
)
from .differences import differences, summary_lines
from .render import to_markdown, write_table
from .study_reference import headline_numbers


@dataclass(frozen=True)
class ReportResult:
    """What :func:`build_report` wrote: the folder, the report, the run it was logged to (None if the
    experiment has no study run), the missing/failed and duplicate runs, tables, figures and the
    figures skipped (name → reason)."""

    out_dir: Path
    report: Path
    logged_to: str | None
    missing: pd.DataFrame
    superseded: pd.DataFrame
    tables: tuple[str, ...]
    figures: tuple[Path, ...]
    skipped: dict[str, str] = field(default_factory=dict)
    headline: tuple[str, ...] = ()

    def summary(self) -> str:
        """What the console shows after a study: the detection table, where the rest is, warnings."""
        detection = self.out_dir / "tables" / "tab1_detection.md"
        lines = [detection.read_text()] if detection.is_file() else []
        lines += list(self.headline)
        lines += [
            f"\nfull report: {self.report}",
            "browse every run: make ui   (MLflow UI on http://127.0.0.1:5000)",
        ]
        if len(self.missing):
            lines.append(
                f"warning: {len(self.missing)} expected runs are missing or failed (see {self.report})"
            )
        return "\n".join(lines)


def _by_method(frames: Mapping[str, pd.DataFrame], runs: pd.DataFrame) -> dict[str, list[pd.DataFrame]]:
    """Per-run frames grouped by the run's fusion method, in the study's method order."""
    method = runs.set_index("run_id")["fusion"]
    grouped: dict[str, list[pd.DataFrame]] = {}
    for run_id, frame in frames.items():
        grouped.setdefault(method[run_id], []).append(frame)
    return {m: grouped[m] for m in tab.ordered_methods(list(grouped))}


@dataclass(frozen=True)
class _FigureSpec:
    name: str
    title: str
    artifact: str
    required: tuple[str, ...]
    methods: tuple[str, ...] | None
    draw: Callable


_FIGURES = (
    _FigureSpec(
        "sparsification_test",
        "Sparsification curves (test)",
        "curves/sparsification_test.csv",
        ("fraction", "curve", "oracle"),
        None,
        fig.sparsification_figure,
    ),
    _FigureSpec(
        "reliability_val",
        "Reliability diagrams (val)",
        "curves/reliability_val.csv",
        ("bin_lo", "bin_hi", "confidence", "accuracy", "count"),
        None,
        functools.partial(fig.reliability_figure, split="val"),
    ),
    _FigureSpec(
        "sigma2_by_outcome_val",
        "σ̂² by outcome, IR and RGB (val)",
        "curves/sigma2_val.csv",
        ("sigma2", "outcome"),
        ("ir", "rgb"),
        fig.sigma2_figure,
    ),
    _FigureSpec(
        "theta_sweep_val",
        "θ_cls sweep (val)",
        "curves/theta_sweep_val.csv",
        ("theta", "acc"),
        None,
        fig.theta_figure,
    ),
)
ATTRIBUTE_COLUMNS = ("sequences", "frames", "acc", "ece", "rho_u_iou", "mean_u")
SIZE_COLUMNS = tab.SIZE_VALUES


def _figures(study: StudyRuns, runs: pd.DataFrame, folder: Path) -> tuple[list[tuple[str, str, str]], dict]:
    """Draw every figure whose input exists; returns (name, title, markdown line) and skip reasons."""
    lines, skipped = [], {}
    for spec in _FIGURES:
        subset = runs if spec.methods is None else runs[runs["fusion"].isin(spec.methods)]
        frames = fetch_csvs(study, subset, spec.artifact, required=spec.required)
        try:
            if not frames:
                raise fig.NoData(f"no `{spec.artifact}` artifact on any selected run")
            path = spec.draw(_by_method(frames, subset), folder / f"{spec.name}.png")
        except fig.NoData as err:
            skipped[spec.name] = str(err)
            lines.append((spec.name, spec.title, f"_Skipped: {err}._"))
            continue
        text = f"![{spec.title}](figures/{path.name})"
        if len(frames) < len(subset):
            text += (
                f"\n\n_{len(subset) - len(frames)} of {len(subset)} selected runs lack `{spec.artifact}`._"
            )
        lines.append((spec.name, spec.title, text))
    return lines, skipped


def acc_variant_of(runs: pd.DataFrame) -> str:
    """The Acc variant of ``runs`` (their ``acc_variant`` tag): one name, ``mixed (…)`` or ``unknown``."""
    names = sorted(set(runs["acc_variant"]) - {""}) if len(runs) else []
    return names[0] if len(names) == 1 else f"mixed ({', '.join(names)})" if names else "unknown"


def _encoding_metrics(study: StudyRuns, selection) -> pd.DataFrame:
    """Metrics of the counted runs at the selection's θ and λ, under every encoding."""
    evals = study.evals
    lam = evals["fusion"].map(selection.lambdas).fillna(canonical("lambda", DEFAULT_LAMBDA))
    ids = evals.loc[
        evals["counted"] & (evals["theta_cls"] == selection.theta_cls) & (evals["lambda"] == lam), "run_id"
    ]
    return study.metrics[study.metrics["run_id"].isin(ids)]


def _tables(study: StudyRuns, selection) -> list[tab.Table]:
    runs = selection.runs
    metrics = selection.metrics(study)
    variant = acc_variant_of(runs)
    attr_runs = runs[runs["fusion"].isin(tab.ATTRIBUTE_METHODS) & (runs["attributes"] != "missing")]
    attributes = fetch_csvs(
        study, attr_runs, "tables/attributes_test.csv", required=ATTRIBUTE_COLUMNS, index_col=0
    )
    size_runs = runs[runs["fusion"].isin(["ir", "rgb"])]
    sizes = fetch_csvs(study, size_runs, "tables/sigma2_size_val.csv", required=SIZE_COLUMNS, index_col=0)
    evals = study.evals
    sweep_ids = evals.loc[
        evals["counted"]
        & (evals["encoding"] == selection.encoding)
        & (evals["theta_cls"] == selection.theta_cls),
        "run_id",
    ]
    setting = f"λ = 1, encoding {selection.encoding or '—'}"
    return [
        tab.detection_table(metrics, variant, setting),
        tab.common_truth_table(metrics, variant, setting),
        tab.conflict_table(metrics),
        tab.presence_table(metrics),
        tab.theta_table(metrics),
        tab.failure_table(metrics),
        tab.attribute_table(stack_csvs(attributes, runs), variant),
        tab.efficiency_table(study.bench, study.bench_tags, metrics),
        tab.sigma2_size_table(stack_csvs(sizes, runs)),
        tab.lambda_table(study.metrics[study.metrics["run_id"].isin(sweep_ids)], variant),
        tab.encoding_table(_encoding_metrics(study, selection), variant),
    ]


SYNTHETIC_HEADING = "synthetic stand-in: the shape is comparable, the absolute values are not"


def vs_study(study: StudyRuns, selection) -> tuple[pd.DataFrame, str]:
    """The study's headline numbers beside ours (mean ± std over seeds of the selected runs, the same
    metric, split and method) with ``difference = ours − study``; and its Markdown page."""
    published = pd.DataFrame(headline_numbers())
    ours = tab.aggregate(selection.metrics(study), ["split", "fusion", "metric"]).rename(
        columns={"fusion": "method", "mean": "ours", "std": "ours_std", "n": "seeds"}
    )
    table = published.merge(ours[["split", "method", "metric", "ours", "ours_std", "seeds"]], how="left")
    table["seeds"] = table["seeds"].fillna(0).astype(int)
    table["difference"] = table["ours"] - table["study"]
    synthetic = (selection.runs["dataset"] == "synthetic").any() if len(selection.runs) else False
    heading = SYNTHETIC_HEADING if synthetic else "the Anti-UAV RGB-T benchmark, as in the study"
    lines = [
        f"# {study.experiment} beside the study — {heading}",
        "",
        f"Ours: mean ± std over seeds ({selection.encoding or '—'} encoding, λ = 1, θ_cls "
        f"{selection.theta_cls or '—'}, Acc variant: {acc_variant_of(selection.runs)}); study: the "
        "published mean (seeds 0–2, real data; Table 7 on an NVIDIA A100). difference = ours − study.",
        "",
        "| table | split | method | metric | study | ours | difference |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in table.itertuples(index=False):
        mine = "—" if r.seeds == 0 else f"{r.ours:.4g} ± {r.ours_std:.2g}" if r.seeds > 1 else f"{r.ours:.4g}"
        diff = "—" if r.seeds == 0 else f"{r.difference:+.4g}"
        name = tab.DISPLAY.get(r.method, r.method)
        lines.append(f"| {r.table} | {r.split} | {name} | {r.metric} | {r.study:.4g} | {mine} | {diff} |")
    return table, "\n".join(lines) + "\n"


def _md_frame(frame: pd.DataFrame) -> str:
    header = (
        "| " + " | ".join(map(str, frame.columns)) + " |\n|" + "|".join("---" for _ in frame.columns) + "|\n"
    )
    body = "".join("| " + " | ".join(str(v) for v in row) + " |\n" for row in frame.itertuples(index=False))
    return header + body


def _header(study: StudyRuns, selection, parent: str | None) -> str:
    evals = study.evals
    counted = evals[evals["counted"]]
    used = selection.runs
    shas = sorted(set(used["git_sha"]) - {""})
    lambdas = ", ".join(f"{tab.DISPLAY.get(m, m)} λ={v or '—'}" for m, v in selection.lambdas.items())
    lines = [
        f"# uavfuse report — {study.experiment}",
        "",
        f"- Tracking URI: `{study.tracking_uri}`; experiment id {study.experiment_id}",
        f"- Generated: {datetime.now(UTC).strftime('%Y-%m-%d %H:%M:%S')} UTC",
        f"- Eval runs: {len(evals)} logged, {len(counted)} counted "
        "(FINISHED, the most recently requested per table cell), "
        f"{len(used)} used in the tables; seeds used: {sorted(set(used['seed'].tolist()))}",
        f"- Selection for tables 1–6, 8 and the figures: encoding={selection.encoding or '—'}, "
        f"θ_cls={selection.theta_cls or '—'}; {lambdas or 'no runs'}",
        f"- git sha of the runs used: {', '.join(shas) if shas else 'not tagged'}",
        f"- Parent run: {f'{parent} (report logged under its `report/` artifacts)' if parent else 'none'}",
    ]
    if len(shas) > 1:
        lines.append("- **Warning:** the runs used come from more than one git sha.")
    variant = acc_variant_of(used)
    lines.append(f"- Acc variant of the runs used: {variant}")
    if variant.startswith("mixed"):
        lines.append("- **Warning:** the runs used mix Acc variants; rerun every method with one variant.")
    versions = sorted(set(used["code_version"]) - {""})
    if len(versions) > 1:
        lines.append(
            f"- **Warning:** the runs used come from {len(versions)} versions of the evaluation code."
        )
    return "\n".join(lines) + "\n"


def _missing_section(missing: pd.DataFrame, expected) -> str:
    text = "## Missing and failed runs\n\n"
    if expected is None:
        text += "No expected runs were given; listed are the eval runs that did not finish.\n\n"
    if missing.empty:
        return text + "None: every expected run finished and no eval run failed.\n"
    return (
        text
        + f"{len(missing)} run(s), not averaged into any table (`missing_runs.csv`):\n\n"
        + _md_frame(missing)
    )


def _superseded_section(study: StudyRuns) -> str:
    text = "## Superseded runs\n\n"
    old = study.superseded
    bench_runs = int(study.bench_tags.get("bench_runs", "0") or 0)
    if old.empty and bench_runs <= 1:
        return text + "None.\n"
    if not old.empty:
        shown = old[[*CELL_COLUMNS, "run_id", "kept_run_id", "changed"]].assign(
            changed=old["changed"].map(lambda text: text if len(text) <= 120 else text[:119] + "…")
        )
        text += (
            f"{len(old)} FINISHED run(s) are not counted: their table cell ({', '.join(CELL_COLUMNS)}) has a "
            "more recently requested run, whose numbers the tables use; `changed` says what differs "
            "(`superseded_runs.csv`):\n\n" + _md_frame(shown)
        )
    if bench_runs > 1:
        text += (
            f"\n{bench_runs} FINISHED bench runs; table 7 uses the newest ({study.bench_tags['run_id']}).\n"
        )
    return text


def build_report(
    tracking_uri: str,
    experiment: str,
    *,
    out_dir: str | Path | None = None,
    expected: Sequence[Mapping[str, object]] | None = None,
    lam: float = DEFAULT_LAMBDA,
    encoding: str = DEFAULT_ENCODING,
    theta_cls: str = DEFAULT_THETA,
    log_to_parent: bool = True,
    stats: StatsConfig | None = None,
) -> ReportResult:
    """Aggregate ``experiment``'s runs at ``tracking_uri`` into ``out_dir`` (default
    ``reports/<experiment>``; module docs). ``expected``: dicts of identity tag values (seed, fusion,
    lambda, theta_cls, encoding; any subset) that must each have a FINISHED run. ``lam``,
    ``encoding``, ``theta_cls``: the cell of tables 1–6, 8 and the figures (collect.select_runs);
    ``stats``: the statistics of the differences table (default :class:`StatsConfig`).
    Raises ConfigError for a missing store or experiment or an ambiguous selection."""
    study = collect_runs(tracking_uri, experiment)
    selection = select_runs(study, lam=lam, encoding=encoding, theta_cls=theta_cls)
    missing = missing_runs(study, expected)
    out = Path(out_dir) if out_dir is not None else Path("reports") / experiment.replace("/", "_")
    parent = study.parent_run_id if log_to_parent else None
    with staged_dir(out) as tmp:
        diff = differences(study, selection, stats or StatsConfig())
        tables = [*_tables(study, selection), diff.table]
        headline = tuple(summary_lines(diff))
        diff.per_sequence.to_csv(tmp / "per_sequence.csv", index=False)
        for table in tables:
            write_table(table, tmp / "tables")
        figure_lines, skipped = _figures(study, selection.runs, tmp / "figures")
        missing.to_csv(tmp / "missing_runs.csv", index=False)
        study.superseded.to_csv(tmp / "superseded_runs.csv", index=False)
        comparison, comparison_md = vs_study(study, selection)
        comparison.to_csv(tmp / "vs_study.csv", index=False)
        (tmp / "vs_study.md").write_text(comparison_md, encoding="utf-8")
        parts = [
            _header(study, selection, parent),
            _missing_section(missing, expected),
            _superseded_section(study),
            "## Summary\n\n"
            + ("".join(f"- {line}\n" for line in headline) or "No comparison could be made.\n"),
        ]
        parts.append("## Tables\n")
        for table in tables:
            links = f"[csv](tables/{table.key}.csv) · [tex](tables/{table.key}.tex)"
            parts.append(f"### {table.title}\n\n{links}\n\n{to_markdown(table)}")
        parts.append("## Figures\n")
        parts += [f"### {title}\n\n{text}\n" for _, title, text in figure_lines]
        (tmp / "report.md").write_text("\n".join(parts), encoding="utf-8")
    if parent is not None:
        mlflow.MlflowClient(tracking_uri).log_artifacts(parent, str(out), artifact_path="report")
    return ReportResult(
        out_dir=out,
        report=out / "report.md",
        logged_to=parent,
        missing=missing,
        superseded=study.superseded,
        tables=tuple(t.key for t in tables),
        figures=tuple(sorted((out / "figures").glob("*.png"))),
        skipped=skipped,
        headline=headline,
    )
