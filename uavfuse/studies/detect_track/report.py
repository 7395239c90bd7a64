"""The detect-track report: Table detect_track (tidy CSV, Markdown, LaTeX), the switching-signal
histograms and the generated findings.

**Tidy** (:func:`tidy_rows`): one row per ``configuration, data, method, split, metric`` with ``mean``,
``std`` (ddof 1) and ``n`` over seeds. The view has a block per data set, a row per configuration and Acc,
mIoU, the TRACK share and switches per 100 frames per method.

**Histograms** (:func:`histogram_figure`, the appendix's): b_fused(uav), σ̂²_best and u_fused on val,
success (IoU ≥ 1e-5) against failure (IoU = 0) among frames with a box, DETECT (top) against TRACK
(bottom), one figure per tracking configuration and method.

**Findings** (:func:`findings`): how many val frames the thresholds come from, then every sentence a
contrast of :mod:`uavfuse.studies.detect_track.differences` with its interval and verdict. The two
explanations the study offers for detect-track not helping: (1) drift a peak-picked score cannot see —
supported where ``detect_track_verify − detect_track_peak`` is *better*; (2) too few absence–reappearance
events — supported where detect-track's gain over ``detect`` on ``reappearance`` − its gain on ``default``
is *better*. An explanation without a *better* contrast has no support; the text says how its contrasts
split over the verdicts and claims nothing else.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from uavfuse.evaluation.statistics import Family, StatsConfig, describe, scheme
from uavfuse.report.figures import save_figure
from uavfuse.report.layout import DISPLAY, Block, Column, Stat, Table, Text, aggregate
from uavfuse.studies.detect_track.differences import FAMILIES

METRICS = ("acc", "miou", "track_share", "switches_per_100")
KEYS = ["configuration", "data", "method", "split", "metric"]
COLUMNS = [*KEYS, "mean", "std", "n"]
MIN_STARTED = 30  # started tracks a DETECT-branch threshold (a 95th percentile) needs to be read at all


def _name(method: str) -> str:
    return DISPLAY.get(method, method)


def tidy_rows(rows: pd.DataFrame) -> pd.DataFrame:
    """Per-seed rows (``seed, configuration, data, method, split, metric, value``) → the tidy table."""
    return aggregate(rows, KEYS)[COLUMNS]


def detect_track_table(tidy: pd.DataFrame, notes: tuple[str, ...] = ()) -> Table:
    """Table detect_track (module docs)."""
    methods = list(dict.fromkeys(tidy.method))
    labels = {"acc": "Acc", "miou": "mIoU", "track_share": "TRACK share", "switches_per_100": "switches/100"}
    columns = [Column("Configuration", "Configuration", "l")]
    columns += [Column(_name(m), _name(m), group=labels[k]) for k in METRICS for m in methods]
    stats = {
        (r.data, r.configuration, r.method, r.metric): Stat(r.mean, r.std, int(r.n))
        for r in tidy.itertuples()
    }
    missing = Stat(np.nan, np.nan, 0)
    blocks = []
    for data in dict.fromkeys(tidy.data):
        rows = []
        for configuration in dict.fromkeys(tidy.configuration):
            cells = [
                dataclasses.replace(
                    stats.get((data, configuration, m, k), missing),
                    digits=1 if k == "switches_per_100" else 3,
                )
                for k in METRICS
                for m in methods
            ]
            rows.append((Text(configuration), *cells))
        blocks.append(Block(tuple(rows), title=f"data: {data}"))
    return Table(
        key="detect_track",
        title="Detect-track: detection only; detect-track with the peak's or the verification head's opinion",
        caption=(
            "Test split, mean ± std over seeds; thresholds calibrated per seed on val (95th percentiles). "
            "TRACK share: frames decided by the tracking branch; switches/100: DETECT↔TRACK changes per "
            "100 frames."
        ),
        tidy=tidy,
        columns=tuple(columns),
        blocks=tuple(blocks),
        notes=notes,
    )


SIGNALS = (("b_uav", r"$b_{fused}(uav)$"), ("sigma2", r"$\hat{\sigma}^2_{best}$"), ("u", r"$u_{fused}$"))


def histogram_figure(samples: Mapping[str, np.ndarray], title: str, path: Path) -> Path:
    """The appendix's histograms of ``samples`` (``track`` bool, ``success`` bool, ``has_box`` bool and the
    three signals, per frame) into ``path``."""
    fig = Figure(figsize=(11, 5.5))
    axes = fig.subplots(2, 3)
    for row, (state, in_state) in enumerate((("DETECT", ~samples["track"]), ("TRACK", samples["track"]))):
        for col, (key, label) in enumerate(SIGNALS):
            ax = axes[row, col]
            values = samples[key]
            usable = in_state & samples["has_box"] & np.isfinite(values)
            for outcome, colour, chosen in (
                ("success", "#2e7d32", usable & samples["success"]),
                ("failure", "#c62828", usable & ~samples["success"]),
            ):
                if chosen.any():
                    ax.hist(
                        values[chosen],
                        bins=30,
                        alpha=0.6,
                        color=colour,
                        label=f"{outcome} ({int(chosen.sum())})",
                    )
            ax.set_title(f"{state}: {label}", fontsize=9)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def _section(title: str, rows: pd.DataFrame, family: Family | None, stats: StatsConfig, label) -> list[str]:
    parts = [f"## {title}", ""]
    if family is None or rows.empty:
        return [*parts, "- not measured", ""]
    parts += [scheme(stats, family), ""]
    parts += ["- " + describe(label(r), r) for r in rows.to_dict("records")]
    return [*parts, ""]


def _support(rows: pd.DataFrame) -> str:
    counts = rows.verdict.value_counts()
    parts = [f"{int(counts.get(v, 0))} {v}" for v in ("better", "equivalent", "inconclusive", "worse")]
    return f"{', '.join(parts)} of {len(rows)}"


def conclusion(e1: pd.DataFrame, e2: pd.DataFrame) -> str:
    """Which explanation the verdicts support: one with a *better* contrast has support."""
    one, two = bool((e1.verdict == "better").any()), bool((e2.verdict == "better").any())
    if e1.empty or e2.empty:
        return "- Both explanations need their contrasts measured; at least one is not."
    if one and not two:
        return "- Only explanation 1 has support (a *better* verify − peak contrast)."
    if two and not one:
        return "- Only explanation 2 has support (a *better* reappearance − default gain)."
    if one and two:
        return "- Both explanations have support: each has at least one *better* contrast."
    both = pd.concat([e1, e2])
    if (both.verdict == "equivalent").all():
        return (
            "- Neither explanation has support: every contrast of both is equivalent (its interval inside "
            "the margin)."
        )
    return f"- Neither explanation has support: no contrast is *better* ({_support(both)} contrasts)."


def calibration_section(thresholds: pd.DataFrame) -> list[str]:
    """How many val frames each data set's switching thresholds come from (``thresholds.csv`` rows: ``data,
    configuration, method, n_started, n_maintained`` per seed): the range over seeds, configurations and
    methods, and the cells below :data:`MIN_STARTED` started tracks, whose DETECT-branch thresholds are
    95th percentiles of too few values to trust."""
    if thresholds.empty:
        return []
    lines = ["## Calibration support (val frames behind each threshold)", ""]
    for data, rows in thresholds.groupby("data", sort=False):
        few = rows[rows.n_started < MIN_STARTED]
        cells = sorted({f"{r.configuration}/{_name(r.method)}" for r in few.itertuples()})
        state = (
            f"below {MIN_STARTED} started in {len(few)} of {len(rows)} (seed, configuration, method) cells "
            f"({', '.join(cells)})"
            if len(few)
            else f"at least {MIN_STARTED} started in every cell"
        )
        lines.append(
            f"- {data}: started tracks {rows.n_started.min()}–{rows.n_started.max()}, maintained frames "
            f"{rows.n_maintained.min()}–{rows.n_maintained.max()}; {state}."
        )
    return [*lines, ""]


def findings(
    diff: pd.DataFrame,
    families: Mapping[str, Family],
    stats: StatsConfig,
    about: Mapping[str, str],
    thresholds: pd.DataFrame | None = None,
) -> str:
    """``findings.md`` from the contrasts (:mod:`uavfuse.studies.detect_track.differences`; module docs) and
    the calibration counts of ``thresholds`` (:func:`calibration_section`)."""
    parts = ["# Detect-track: findings", "", *(f"- {k}: {v}" for k, v in about.items()), ""]
    parts += calibration_section(pd.DataFrame() if thresholds is None else thresholds)
    parts += [
        "Every statement below is a contrast in test Acc with its interval and verdict "
        "(`tables/differences.csv`); each section is one family.",
        "",
    ]
    of = {name: diff[diff.family == name] for name in FAMILIES}
    parts += _section(
        "Does detect-track beat detection only?",
        of["detect-track vs detect"],
        families.get("detect-track vs detect"),
        stats,
        lambda r: f"{r['data']}, {_name(r['method'])}: {r['configuration']} − detect",
    )
    parts += _section(
        "Tracking itself: detect-track − detection under the same DETECT-branch gates",
        of["tracking effect"],
        families.get("tracking effect"),
        stats,
        lambda r: f"{r['data']}, {_name(r['method'])}: {r['comparison']}",
    )
    parts += _section(
        "The gates alone: detection under detect-track's DETECT-branch thresholds − detection",
        of["gating effect"],
        families.get("gating effect"),
        stats,
        lambda r: f"{r['data']}, {_name(r['method'])}: {r['comparison']}",
    )
    parts += _section(
        "Explanation 1: a peak-picked score cannot see drift",
        of["verify vs peak"],
        families.get("verify vs peak"),
        stats,
        lambda r: f"{r['data']}, {_name(r['method'])}: verify − peak",
    )
    parts += _section(
        "Explanation 2: too few absence–reappearance events",
        of["reappearance vs default"],
        families.get("reappearance vs default"),
        stats,
        lambda r: (
            f"{_name(r['method'])}, {r['configuration']}: gain over detect on reappearance − on default"
        ),
    )
    e1, e2 = of["verify vs peak"], of["reappearance vs default"]
    parts += ["## Which explanation the numbers support", ""]
    parts.append(
        f"- Explanation 1 (verify − peak): {_support(e1)} contrasts."
        if len(e1)
        else "- Explanation 1: not measured."
    )
    parts.append(
        f"- Explanation 2 (reappearance − default gain): {_support(e2)} contrasts."
        if len(e2)
        else "- Explanation 2: not measured (needs both data sets, default and reappearance)."
    )
    parts.append(conclusion(e1, e2))
    return "\n".join(parts) + "\n"
