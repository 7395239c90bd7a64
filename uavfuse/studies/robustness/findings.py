"""``findings.md``: what the robustness numbers say, written from them (a rerun on other data rewrites it).

Verdict rule (stated in the file): in a condition (corruption, severity) under one encoding and λ, a
DBF method *beats* ABF when the mean of its per-seed Acc differences exceeds +:data:`TOLERANCE` and
every seed's difference has that sign; it *loses* when the mean is below −:data:`TOLERANCE` with every
seed agreeing; otherwise the two *tie*. Nothing here is tuned: the corruptions are fixed beforehand.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from uavfuse.report.layout import DISPLAY

TOLERANCE = 0.005
TOP = 5
STREAM_OF = {"visible": "rgb", "infrared": "ir"}
OTHER = {"visible": "ir", "infrared": "rgb"}
PAIR_METRICS = ("conflict_p99", "conflict_max")


def verdict(mean: float, n: int, agree: int) -> str:
    """``beats`` / ``loses`` / ``ties`` under the module's rule."""
    if n > 0 and agree == n and mean > TOLERANCE:
        return "beats"
    if n > 0 and agree == n and mean < -TOLERANCE:
        return "loses"
    return "ties"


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


def comparison_section(paired: pd.DataFrame) -> list[str]:
    lines = [
        "## DBF and DBF-doc against ABF (test Acc)",
        "",
        f"A method beats ABF in a condition when its mean per-seed Acc difference exceeds +{TOLERANCE} and "
        f"every seed agrees in sign, loses below −{TOLERANCE} with every seed agreeing, and ties otherwise "
        "(severity 0, the clean frames, counted once).",
        "",
        "| comparison | encoding | λ | beats | ties | loses | largest gain | largest loss |",
        "|---|---|---|---|---|---|---|---|",
    ]
    acc = paired[paired.metric == "acc"].copy()
    clean = acc.severity == 0
    acc = pd.concat([acc[~clean], acc[clean].drop_duplicates(["comparison", "encoding", "lambda"])])
    acc["verdict"] = [verdict(r.mean, r.n, r.sign_agree) for r in acc.itertuples()]
    anywhere = False
    for (comparison, encoding, lam), group in acc.groupby(["comparison", "encoding", "lambda"], sort=False):
        counts = group.verdict.value_counts()
        best, worst = group.loc[group["mean"].idxmax()], group.loc[group["mean"].idxmin()]
        anywhere |= bool((group.verdict != "ties").any())
        name = "DBF−ABF" if comparison == "dbf_minus_abf" else "DBF-doc−ABF"
        lines.append(
            f"| {name} | {encoding} | {lam:g} | {counts.get('beats', 0)} | {counts.get('ties', 0)} | "
            f"{counts.get('loses', 0)} | {best['mean']:+.4f} ({_condition(best)}) | "
            f"{worst['mean']:+.4f} ({_condition(worst)}) |"
        )
    lines.append("")
    if not anywhere:
        lines.append(
            "**No difference anywhere:** in every condition, DBF and DBF-doc tie with ABF under this rule."
        )
    else:
        decided = acc[acc.verdict != "ties"].sort_values("mean", key=np.abs, ascending=False).head(2 * TOP)
        lines.append("Conditions with a verdict (largest first):")
        lines.append("")
        lines += [
            f"- {'DBF' if r['comparison'] == 'dbf_minus_abf' else 'DBF-doc'} {r['verdict']} ABF under "
            f"{_condition(pd.Series(r))} ({r['encoding']}, λ = {r['lambda']:g}): {r['mean']:+.4f} ± "
            f"{r['std']:.4f}, {int(r['sign_agree'])}/{int(r['n'])} seeds"
            for r in decided.to_dict("records")
        ]
    return [*lines, ""]


def signal_section(paired: pd.DataFrame, lam: float = 1.0) -> list[str]:
    """Whether DBF's and DBF-doc's u flags failures better than ABF's: the paired differences in
    ``auroc_fail_u`` at ``lam``, where they are largest."""
    auroc = paired[(paired.metric == "auroc_fail_u") & (paired["lambda"] == lam)].dropna(subset=["mean"])
    if auroc.empty:
        return []
    lines = [
        f"## u as a failure signal (AUROC of u for a reported box with IoU < 0.5, λ = {lam:g})",
        "",
        "Mean over conditions of the paired difference against ABF, and the conditions where it is largest:",
        "",
    ]
    for (comparison, encoding), group in auroc.groupby(["comparison", "encoding"], sort=False):
        name = "DBF−ABF" if comparison == "dbf_minus_abf" else "DBF-doc−ABF"
        if (group["mean"] == 0).all():
            lines.append(f"- {name}, {encoding}: 0 in every condition (the same u ranking as ABF).")
            continue
        top = group.sort_values("mean", ascending=False).head(3)
        where = "; ".join(
            f"{_condition(r)} {r.mean:+.3f} ({int(r.sign_agree)}/{int(r.n)} seeds)" for r in top.itertuples()
        )
        lines.append(f"- {name}, {encoding}: mean {group['mean'].mean():+.4f}; largest: {where}.")
    return [*lines, ""]


def fusion_section(tidy: pd.DataFrame, encoding: str = "vacuous") -> list[str]:
    """Where fusion (ABF, whose box is DMS's) falls below the better single stream, on mean Acc."""
    acc = tidy[(tidy.metric == "acc") & (tidy.encoding == encoding) & (tidy["lambda"] == 1.0)]
    table = acc.pivot_table(index=["modality", "corruption", "severity"], columns="method", values="mean")
    if not {"abf", "ir", "rgb"} <= set(table.columns):
        return []
    gap = (table["abf"] - table[["ir", "rgb"]].max(axis=1)).dropna()
    clean = gap.index.get_level_values("severity") == 0
    gap = pd.concat([gap[clean].head(1), gap[~clean]])  # the clean frames counted once
    below = gap[gap < -TOLERANCE].sort_values()
    lines = [
        "## Fusion against the better single stream (test Acc)",
        "",
        f"ABF ({encoding} encoding) is at least as good as the better of IR and RGB (within {TOLERANCE}) "
        f"in {int((gap >= -TOLERANCE).sum())} of {len(gap)} conditions; it falls below it in {len(below)}"
        + (":" if len(below) else "."),
        "",
    ]
    for key, value in below.head(2 * TOP).items():
        row = table.loc[key]
        better = "IR" if row["ir"] >= row["rgb"] else "RGB"
        lines.append(
            f"- {key[0]}/{key[1]} s{int(key[2])}: {value:+.3f} (ABF {row['abf']:.3f} against {better} "
            f"{max(row['ir'], row['rgb']):.3f})"
        )
    return [*lines, ""]


def sanity_section(tidy: pd.DataFrame) -> list[str]:
    lines = ["## Sanity checks", ""]
    for modality, corruption in (("infrared", "crossover"), ("visible", "low_light")):
        method = STREAM_OF[modality]
        acc = _value(tidy, "acc", method, modality=modality, corruption=corruption)
        if acc.empty or 4 not in set(acc.severity):
            continue
        clean, worst = acc[acc.severity == 0]["mean"].iloc[0], acc[acc.severity == 4]["mean"].iloc[0]
        lines.append(
            f"- {modality} {corruption} at severity 4: {DISPLAY[method]} Acc {worst:.3f} against "
            f"{clean:.3f} clean ({'lower' if worst < clean else 'NOT lower'})."
        )
    own = tidy[~tidy.metric.isin(PAIR_METRICS)]  # C is the pair's, not a stream's own
    single = own[own.method.isin(OTHER.values()) & own.modality.isin(OTHER)]
    other = single[single.method == single.modality.map(OTHER)]
    clean = other[other.severity == 0].set_index(["corruption", "modality", "method", "encoding", "metric"])[
        "mean"
    ]
    shifted = other.set_index(["corruption", "modality", "method", "encoding", "metric"])["mean"] - clean
    if shifted.notna().any():
        lines.append(
            f"- The other stream's own metrics under a single-modality corruption: largest change "
            f"{np.nanmax(np.abs(shifted.to_numpy())):.3g} (0 means untouched, as it must be)."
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
    tidy: pd.DataFrame, paired: pd.DataFrame, views: pd.DataFrame | None, about: Mapping[str, str]
) -> str:
    """The text of ``findings.md``; ``about`` lists the run's facts (data, seeds, frames, θ rule)."""
    head = ["# Robustness findings", "", "Generated from the numbers of this run; do not edit by hand.", ""]
    head += [f"- **{k}:** {v}" for k, v in about.items()]
    parts = [*head, "", *conflict_section(tidy), *comparison_section(paired), *signal_section(paired)]
    parts += fusion_section(tidy)
    parts += sanity_section(tidy)
    if views is not None and not views.empty:
        parts += views_section(views, about.get("extra view", "an extra view"))
    return "\n".join(parts)
