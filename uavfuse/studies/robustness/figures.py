"""The robustness study's figures (PNG, matplotlib's Agg canvas as in :mod:`uavfuse.report.figures`).

- :func:`acc_figure`: test Acc against severity per method (mean ± std band over seeds), one panel per
  corruption (one encoding, DBF methods at λ = 1).
- :func:`conflict_figure`: the distribution of the inter-stream conflict C over both-detect frames,
  pooled over seeds, one box per severity, one panel per corruption (symlog y: most C are ~0); one
  figure per encoding.
- :func:`uncertainty_figure`: u_fused of right against wrong decisions (see
  :func:`uavfuse.studies.robustness.evaluate.decision_correct`) under the condition and encoding with the
  strongest conflict, per method, pooled over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from uavfuse.report.figures import COLOURS, plot_band, save_figure
from uavfuse.report.layout import DISPLAY, ordered_methods

PANEL_COLUMNS = 4
UNCERTAINTY_BINS = np.linspace(0.0, 1.0, 26)


def _panels(count: int, width: float = 3.4, height: float = 2.6):
    cols = min(PANEL_COLUMNS, count)
    rows = math.ceil(count / cols)
    fig = Figure(figsize=(width * cols, height * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[count:]:
        ax.set_visible(False)
    return fig, axes


def acc_figure(tidy: pd.DataFrame, encoding: str, lam: float, path: Path) -> Path:
    """Acc against severity per method, a panel per corruption (``tidy``: the robustness table)."""
    view = tidy[(tidy.metric == "acc") & (tidy.encoding == encoding) & (tidy["lambda"] == lam)]
    corruptions = list(view[["modality", "corruption"]].drop_duplicates().itertuples(index=False))
    fig, axes = _panels(len(corruptions))
    for ax, (modality, corruption) in zip(axes, corruptions, strict=False):
        panel = view[(view.modality == modality) & (view.corruption == corruption)]
        for method in ordered_methods(panel.method.unique()):
            curve = panel[panel.method == method].sort_values("severity")
            plot_band(
                ax, curve.severity, curve["mean"], curve["std"], COLOURS[method], DISPLAY[method], marker="o"
            )
        ax.set_title(f"{modality} / {corruption}", fontsize=9)
        ax.set_xticks(range(5))
        ax.set_xlabel("severity")
        ax.set_ylabel("test Acc")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Acc against corruption severity ({encoding} encoding, λ = {lam:g} for DBF methods)")
    return save_figure(fig, path)


def conflict_figure(conflicts: Mapping[tuple[str, str, int], np.ndarray], encoding: str, path: Path) -> Path:
    """Box plots of C per severity, a panel per corruption; ``conflicts[(modality, corruption, severity)]``
    holds C over both-detect frames, pooled over seeds."""
    corruptions = list(dict.fromkeys((m, c) for m, c, _ in conflicts))
    fig, axes = _panels(len(corruptions))
    for ax, (modality, corruption) in zip(axes, corruptions, strict=False):
        severities = sorted(s for m, c, s in conflicts if (m, c) == (modality, corruption))
        data = [conflicts[(modality, corruption, s)] for s in severities]
        ax.boxplot(
            [d if d.size else np.array([np.nan]) for d in data],
            positions=severities,
            widths=0.6,
            showfliers=True,
        )
        ax.set_yscale("symlog", linthresh=1e-4)
        ax.set_title(f"{modality} / {corruption}", fontsize=9)
        ax.set_xlabel("severity")
        ax.set_ylabel("C (both detect)")
    fig.suptitle(f"Inter-stream conflict C per condition ({encoding} encoding, frames where both detect)")
    return save_figure(fig, path)


def uncertainty_figure(samples: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str, path: Path) -> Path:
    """Per method, histograms of u_fused for right and wrong decisions; ``samples[method]`` = (u, correct)."""
    methods = ordered_methods(list(samples))
    fig, axes = _panels(len(methods), width=3.2)
    for ax, method in zip(axes, methods, strict=False):
        u, correct = samples[method]
        for mask, label, colour in ((correct, "right", "C2"), (~correct, "wrong", "C3")):
            weights = np.full(int(mask.sum()), 1.0 / max(int(mask.sum()), 1))
            ax.hist(
                u[mask],
                bins=UNCERTAINTY_BINS,
                weights=weights,
                alpha=0.55,
                color=colour,
                label=f"{label} (n={int(mask.sum())})",
            )
        ax.set_title(DISPLAY[method], fontsize=9)
        ax.set_xlabel("u_fused")
        ax.set_ylabel("fraction of frames")
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return save_figure(fig, path)
