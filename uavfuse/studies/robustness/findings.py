"""``findings.md``: what the robustness numbers say, written from them (a rerun on other data rewrites it).

Every comparison it states is a row of ``tables/differences.csv``: a paired interval over (seed,
sequence) and a verdict corrected over its family (:mod:`uavfuse.evaluation.statistics`; the scheme is
stated in the file). The conflict and N-view sections describe measured values and compare nothing.
Nothing here is tuned: the corruptions are fixed beforehand.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from uavfuse.evaluation.statistics import VERDICTS, Family, StatsConfig, describe, scheme
from uavfuse.report.layout import DISPLAY

TOP = 5
STREAM_OF = {"visible": "rgb", "infrared": "ir"}
OTHER = {"visible": "ir", "infrared": "rgb"}
PAIR_METRICS = ("conflict_p99", "conflict_max")


def _condition(r) -> str:
    return f"{r.modality}/{r.corruption} s{int(r.severity)}"


def _value(tidy: pd.DataFrame, metric: str, method: str, encoding: str = "vacuous", **where) -> pd.DataFrame:
    rows = tidy[(tidy.metric == metric) & (tidy.method == method) & (tidy.encoding == encoding)]
    rows = rows.dropna(subset=["mean"])
    for key, value in where.items():
        rows = rows[rows[key] == value]
    return rows


def conflict_section(tidy: pd.DataFrame) -> list[str]:
    lines = ["## Where conflict appears", ""]
    for encoding in dict.fromkeys(tidy.encoding):
        c = _value(tidy, "conflict_p99", "abf", encoding)
        clean = c[c.severity == 0]["mean"]
        worst = c[c.severity > 0].sort_values("mean", ascending=False).head(TOP)
        cmax = _value(tidy, "conflict_max", "abf", encoding)
        p99 = f"C p99 (both detect) = {clean.max():.2e}" if len(clean) else "no frame where both detect"
        if not len(worst):
            largest = "none (no frame where both streams detect)"
        elif worst["mean"].max() == 0:
            largest = "0 under every corruption"
        else:
            largest = "; ".join(f"{_condition(r)} {r.mean:.3g} ± {r.std:.2g}" for r in worst.itertuples())
        lines.append(
            f"- **{encoding} encoding.** Clean test frames: {p99}, max C = "
            f"{cmax[cmax.severity == 0]['mean'].max():.2e}. Largest C p99 under a corruption: {largest}. "
            f"Largest max C: {cmax['mean'].max():.3g} ({_condition(cmax.loc[cmax['mean'].idxmax()])})."
        )
    return [*lines, ""]


def _where(r) -> str:
    return "clean" if int(r["severity"]) == 0 else f"{r['modality']}/{r['corruption']} s{int(r['severity'])}"


def _counts(group: pd.DataFrame) -> dict[str, int]:
    counts = group.verdict.value_counts()
    return {v: int(counts.get(v, 0)) for v in VERDICTS}


def comparison_section(diff: pd.DataFrame, family: Family | None, stats: StatsConfig) -> list[str]:
    """DBF and DBF-doc against ABF: verdict counts per encoding and λ, and every decided condition."""
    rows = diff[diff.family == "dbf vs abf"]
    lines = ["## DBF and DBF-doc against ABF (test Acc)", ""]
    if family is None or rows.empty:
        return [*lines, "Not measured: no condition has both arms.", ""]
    lines += [
        scheme(stats, family, "conditions × encodings × λ × {DBF, DBF-doc}"),
        "",
        "| comparison | encoding | λ | better | equivalent | inconclusive | worse |",
        "|---|---|---|---|---|---|---|",
    ]
    keyed = rows.assign(
        encoding=rows.arm_a.str.split("/").str[2], lam=rows.arm_a.str.split("/").str[1].astype(float)
    )
    for (comparison, encoding, lam), group in keyed.groupby(["comparison", "encoding", "lam"], sort=False):
        c = _counts(group)
        name = "DBF − ABF" if comparison.startswith("dbf −") else "DBF-doc − ABF"
        lines.append(
            f"| {name} | {encoding} | {lam:g} | {c['better']} | {c['equivalent']} | {c['inconclusive']} | "
            f"{c['worse']} |"
        )
    lines.append("")
    decided = rows[rows.verdict.isin(["better", "worse"])]
    if decided.empty:
        c = _counts(rows)
        lines.append(
            f"No condition where DBF or DBF-doc is better or worse than ABF at q < {stats.alpha:g}: of the "
            f"m = {family.m} comparisons, {c['equivalent']} are equivalent (interval inside "
            f"±{stats.margin:g}) and {c['inconclusive']} inconclusive."
        )
    else:
        lines += ["Conditions with a verdict (largest first):", ""]
        for r in decided.sort_values("mean", key=np.abs, ascending=False).head(2 * TOP).to_dict("records"):
            lines.append("- " + describe(f"{r['arm_a']} − {r['arm_b']} under {_where(r)}", r, 4))
    return [*lines, ""]


def signal_section(paired: pd.DataFrame) -> list[str]:
    """Where the AUROC of u (pooled over frames) stands: its per-seed differences are in the paired table;
    no interval is computed for them, so no conclusion is drawn."""
    if paired[paired.metric == "auroc_fail_u"].dropna(subset=["mean"]).empty:
        return []
    return [
        "## u as a failure signal",
        "",
        "The AUROC of u for a reported box with IoU < 0.5 is pooled over frames; its per-seed differences "
        "against ABF are in `tables/paired_differences.csv`. They carry no interval, so this file draws no "
        "conclusion from them.",
        "",
    ]


def fusion_section(diff: pd.DataFrame, family: Family | None, stats: StatsConfig) -> list[str]:
    """ABF against the better single stream (chosen on clean val), both on the common ground truth: verdict
    counts per encoding and the conditions where ABF is worse or better."""
    rows = diff[diff.family == "fused vs better single"]
    if family is None or rows.empty:
        return []
    lines = [
        "## Fusion against the better single stream (test Acc, common ground truth)",
        "",
        "Both arms on the common ground truth: the target present iff present in either modality, a box "
        "scored against its own modality's labels.",
        "",
        scheme(stats, family, "conditions × encodings"),
        "",
    ]
    for encoding, group in rows.groupby(rows.arm_a.str.split("/").str[2], sort=False):
        c = _counts(group)
        single = DISPLAY.get(group.arm_b.iloc[0].split("/")[0], group.arm_b.iloc[0])
        lines.append(
            f"- **{encoding} encoding**, ABF − {single} (the better single stream on clean val) over "
            f"{len(group)} conditions: better in {c['better']}, equivalent in {c['equivalent']}, "
            f"inconclusive in {c['inconclusive']}, worse in {c['worse']}."
        )
        for verdict_name in ("worse", "better"):
            chosen = group[group.verdict == verdict_name].sort_values("mean", key=np.abs, ascending=False)
            for r in chosen.head(TOP).to_dict("records"):
                lines.append("  - " + describe(f"ABF − {single} under {_where(r)}", r))
    return [*lines, ""]


def theta_section(diff: pd.DataFrame, family: Family | None, stats: StatsConfig) -> list[str]:
    """Acc at θ_cls calibrated on the condition's own val split against Acc at the clean-val θ_cls: verdict
    counts per method and encoding, the clean row (the smaller calibration set alone) and the largest
    decided gains."""
    rows = diff[diff.family == "condition θ vs clean θ"]
    if family is None or rows.empty:
        return []
    lines = [
        "## θ_cls from the condition's val split against θ_cls from clean val (test Acc)",
        "",
        "If fusion cannot use u under a corruption only because a clean θ does not transfer, Acc at a θ "
        "calibrated on the corrupted val split is higher. The clean condition's row compares the two "
        "calibration sets alone (strided val frames against every val frame).",
        "",
        scheme(stats, family, "conditions × encodings × methods"),
        "",
        "| method | encoding | better | equivalent | inconclusive | worse |",
        "|---|---|---|---|---|---|",
    ]
    keyed = rows.assign(
        method=rows.arm_a.str.split("/").str[0],
        encoding=rows.arm_a.str.split("/").str[2].str.split(" ").str[0],
    )
    for (method, encoding), group in keyed.groupby(["method", "encoding"], sort=False):
        c = _counts(group[group.severity > 0])
        lines.append(
            f"| {DISPLAY.get(method, method)} | {encoding} | {c['better']} | {c['equivalent']} | "
            f"{c['inconclusive']} | {c['worse']} |"
        )
    lines += ["", "Counts over the corrupted conditions (severity ≥ 1). The clean rows:", ""]
    for r in keyed[keyed.severity == 0].to_dict("records"):
        name = f"{DISPLAY.get(r['method'], r['method'])} ({r['encoding']}), condition-val θ − clean-val θ"
        lines.append("- " + describe(name, r))
    decided = keyed[(keyed.severity > 0) & keyed.verdict.isin(["better", "worse"])]
    if not decided.empty:
        lines += ["", "Corrupted conditions with a verdict (largest first):", ""]
        for r in decided.sort_values("mean", key=np.abs, ascending=False).head(2 * TOP).to_dict("records"):
            lines.append("- " + describe(f"{r['comparison']} ({r['encoding']}) under {_where(r)}", r))
    return [*lines, ""]


def sanity_section(tidy: pd.DataFrame, diff: pd.DataFrame, stats: StatsConfig) -> list[str]:
    """Each stream under its own reference corruption at severity 4 against clean (with its interval), and
    whether a single-modality corruption leaves the other stream's own metrics untouched."""
    lines = ["## Sanity checks", ""]
    for r in diff[diff.family == "sanity"].to_dict("records"):
        lines.append("- " + describe(f"{r['arm_a']} Acc under {_where(r)} − clean", r))
    own = tidy[~tidy.metric.isin(PAIR_METRICS)]  # C is the pair's, not a stream's own
    single = own[own.method.isin(OTHER.values()) & own.modality.isin(OTHER)]
    other = single[single.method == single.modality.map(OTHER)]
    index = ["corruption", "modality", "method", "encoding", "metric"]
    clean = other[other.severity == 0].set_index(index)["mean"]
    shifted = other.set_index(index)["mean"] - clean
    if shifted.notna().any():
        largest = float(np.nanmax(np.abs(shifted.to_numpy())))
        state = "untouched" if largest == 0 else "changed: the corruption reaches the other stream"
        lines.append(
            f"- The other stream's own metrics under a single-modality corruption: largest change "
            f"{largest:.3g} ({state})."
        )
    return [*lines, ""]


def views_section(views: pd.DataFrame, extra: str) -> list[str]:
    lines = ["## N views", ""]
    for method in dict.fromkeys(views.method):
        acc = views[(views.method == method) & (views.metric == "acc") & (views.encoding == "vacuous")]
        parts = [f"{r.views}: {r.mean:.3f} ± {r.std:.3f}" for r in acc.itertuples()]
        lines.append(f"- {DISPLAY[method]} Acc (vacuous), {'; '.join(parts)}.")
    lines.append(f"- The third view is {extra}.")
    return [*lines, ""]


def findings(
    tidy: pd.DataFrame,
    paired: pd.DataFrame,
    diff: pd.DataFrame,
    families: Mapping[str, Family],
    stats: StatsConfig,
    views: pd.DataFrame | None,
    about: Mapping[str, str],
) -> str:
    """The text of ``findings.md``: ``tidy`` and ``paired`` the seed-level tables, ``diff`` and ``families``
    the comparisons (:mod:`uavfuse.studies.robustness.differences`); ``about`` lists the run's facts."""
    head = ["# Robustness findings", "", "Generated from the numbers of this run; do not edit by hand.", ""]
    head += [f"- **{k}:** {v}" for k, v in about.items()]
    parts = [*head, "", *conflict_section(tidy)]
    parts += comparison_section(diff, families.get("dbf vs abf"), stats)
    parts += signal_section(paired)
    parts += fusion_section(diff, families.get("fused vs better single"), stats)
    parts += theta_section(diff, families.get("condition θ vs clean θ"), stats)
    parts += sanity_section(tidy, diff, stats)
    if views is not None and not views.empty:
        parts += views_section(views, about.get("extra view", "an extra view"))
    return "\n".join(parts)
