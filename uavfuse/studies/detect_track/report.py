"""The detect-track report: Table detect_track (tidy CSV, Markdown, LaTeX), the switching-signal
histograms and the generated findings.

**Tidy** (:func:`tidy_rows`): one row per ``configuration, data, method, split, metric`` with ``mean``,
``std`` (ddof 1) and ``n`` over seeds. The view has a block per data set, a row per configuration and Acc,
mIoU, the TRACK share and switches per 100 frames per method.

**Histograms** (:func:`histogram_figure`, the appendix's): b_fused(uav), σ̂²_best and u_fused on val,
success (IoU ≥ 1e-5) against failure (IoU = 0) among frames with a box, DETECT (top) against TRACK
(bottom), one figure per tracking configuration and method.

**Findings** (:func:`findings`): the two explanations the study offers for detect-track not helping,
tested on Acc with the rule TOL = 0.005, every seed agreeing in sign: (1) drift a peak-picked score
cannot see — supported where ``detect_track_verify`` beats ``detect_track_peak``; (2) too few
absence–reappearance events — supported where detect-track's gain over ``detect`` is larger on
``reappearance`` than on ``default``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from uavfuse.report.figures import save_figure
from uavfuse.report.layout import DISPLAY, Block, Column, Stat, Table, Text, aggregate

METRICS = ("acc", "miou", "track_share", "switches_per_100")
TOL = 0.005
KEYS = ["configuration", "data", "method", "split", "metric"]
COLUMNS = [*KEYS, "mean", "std", "n"]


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


def _differences(rows: pd.DataFrame, data: str, method: str, a: str, b: str) -> pd.Series:
    """Test Acc of configuration ``a`` − ``b`` per seed (indexed by seed; empty when either is missing)."""
    acc = rows[
        (rows.metric == "acc") & (rows.split == "test") & (rows.data == data) & (rows.method == method)
    ]
    by = acc.pivot_table(index="seed", columns="configuration", values="value")
    if a not in by or b not in by:
        return pd.Series(dtype=float)
    return (by[a] - by[b]).dropna()


def verdict(diffs: pd.Series | np.ndarray) -> str:
    """``higher`` / ``lower`` / ``no difference`` by the rule of the module docs."""
    diffs = np.asarray(diffs, dtype=float)
    if diffs.size == 0:
        return "not measured"
    mean = float(diffs.mean())
    if mean > TOL and (diffs > 0).all():
        return "higher"
    if mean < -TOL and (diffs < 0).all():
        return "lower"
    return "no difference"


def _line(label: str, diffs: pd.Series) -> str:
    if diffs.size == 0:
        return f"- {label}: not measured"
    return (
        f"- {label}: {diffs.mean():+.3f} (per seed {', '.join(f'{d:+.3f}' for d in diffs)}): {verdict(diffs)}"
    )


def findings(rows: pd.DataFrame, about: Mapping[str, str], methods: Sequence[str]) -> str:
    """``findings.md`` from the per-seed rows (module docs)."""
    datas = list(dict.fromkeys(rows.data))
    parts = ["# Detect-track: findings", "", *(f"- {k}: {v}" for k, v in about.items()), ""]
    parts += [
        f"Verdict rule: a mean per-seed Acc difference beyond ±{TOL} with every seed agreeing in sign.",
        "",
    ]
    parts += ["## Does detect-track beat detection only?", ""]
    for data in datas:
        for m in methods:
            for config in ("detect_track_peak", "detect_track_verify"):
                parts.append(
                    _line(
                        f"{data}, {_name(m)}: {config} − detect",
                        _differences(rows, data, m, config, "detect"),
                    )
                )
    parts += ["", "## Explanation 1: a peak-picked score cannot see drift", ""]
    supported1 = []
    for data in datas:
        for m in methods:
            diffs = _differences(rows, data, m, "detect_track_verify", "detect_track_peak")
            supported1.append(verdict(diffs) == "higher")
            parts.append(_line(f"{data}, {_name(m)}: verify − peak", diffs))
    parts += ["", "## Explanation 2: too few absence–reappearance events", ""]
    supported2 = []
    if {"default", "reappearance"} <= set(datas):
        for m in methods:
            for config in ("detect_track_peak", "detect_track_verify"):
                gain_re = _differences(rows, "reappearance", m, config, "detect")
                gain_de = _differences(rows, "default", m, config, "detect")
                diffs = (gain_re - gain_de).dropna()  # seed by seed
                supported2.append(verdict(diffs) == "higher")
                parts.append(
                    _line(f"{_name(m)}, {config}: gain over detect on reappearance − on default", diffs)
                )
    else:
        parts.append("- needs both data sets (default and reappearance)")
    parts += ["", "## Which explanation the numbers support", ""]
    one = f"{sum(supported1)} of {len(supported1)} comparisons" if supported1 else "no comparison"
    two = f"{sum(supported2)} of {len(supported2)} comparisons" if supported2 else "no comparison"
    parts.append(f"- Explanation 1 (verification sees drift): supported in {one}.")
    parts.append(f"- Explanation 2 (reappearance events are what detect-track needs): supported in {two}.")
    if supported1 and supported2:
        if any(supported1) and not any(supported2):
            parts.append("- The numbers favour explanation 1.")
        elif any(supported2) and not any(supported1):
            parts.append("- The numbers favour explanation 2.")
        elif any(supported1) and any(supported2):
            parts.append("- Both explanations find support.")
        else:
            parts.append(
                "- Neither explanation finds support on these data: detect-track changes Acc too little."
            )
    return "\n".join(parts) + "\n"
