"""The report's figures (PNG) drawn on matplotlib's Agg canvas (``Figure`` + ``FigureCanvasAgg``; no
pyplot, so no global backend state); curves are mean ± std (ddof=1) bands over seeds.

- :func:`sparsification_figure`: per method, the sparsification curve and its oracle (left) and the
  gap curve − oracle (right, its area is AUSE_σ) against the fraction of frames removed, averaged
  point-wise over seeds (:func:`band`: on the seeds' shared fraction grid, else after linear
  interpolation on a common 101-point grid).
- :func:`reliability_figure`: one panel per method; per confidence bin (rows with count > 0) the mean
  over seeds of the bin's accuracy (± std) at the mean confidence, bars over the bin, the diagonal.
- :func:`sigma2_figure`: σ̂² of successes and failures for IR and RGB, pooled over seeds, as density
  histograms on 40 log-spaced bins (log x; each bar = fraction of that outcome's frames, i.e. a
  histogram of log σ̂²); the title gives the pooled OVL of log σ̂² (50 bins, as
  :func:`uavfuse.metrics.overlap_coefficient`) and the AUROC of σ̂² for failure.
- :func:`theta_figure`: val Acc against θ_cls per method.

Inputs are per-method lists of the per-seed artifact frames (columns of the MLflow schema). Runs
whose frame has no finite row are left out of a figure; with nothing left it raises :class:`NoData`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uavfuse.metrics import auroc, overlap_coefficient
from uavfuse.names import REPORT_ORDER

from .layout import DISPLAY

GRID_POINTS = 101
SIGMA2_BINS = 40
COLOURS = dict(zip(REPORT_ORDER, [f"C{i}" for i in range(len(REPORT_ORDER))], strict=True))


class NoData(ValueError):
    """A figure has no finite input to draw."""


def _usable(
    data: Mapping[str, Sequence[pd.DataFrame]], columns: Sequence[str]
) -> dict[str, list[pd.DataFrame]]:
    """Per method, the frames with at least one row where every ``columns`` value is finite."""
    cols = list(columns)
    kept = {
        m: [f for f in frames if np.isfinite(f[cols].to_numpy(float)).all(axis=1).any()]
        for m, frames in data.items()
    }
    kept = {m: frames for m, frames in kept.items() if frames}
    if not kept:
        raise NoData(f"no finite ({', '.join(cols)}) values on any selected run")
    return kept


def band(curves: Sequence[pd.DataFrame], x: str, y: str, points: int = GRID_POINTS):
    """Grid, mean, std (ddof=1; NaN with one curve) of ``y`` over ``curves``. Curves sharing one
    ``x`` grid are averaged on it as they are; otherwise each is interpolated linearly in ``x`` on
    ``points`` grid points spanning the ``x`` range every curve covers."""
    clean = [c[[x, y]][np.isfinite(c[[x, y]].to_numpy(float)).all(axis=1)].sort_values(x) for c in curves]
    clean = [c for c in clean if len(c)]
    if not clean:
        raise NoData(f"no finite ({x}, {y}) points in any curve")
    first = clean[0][x].to_numpy(float)
    if all(len(c) == len(first) and np.array_equal(c[x].to_numpy(float), first) for c in clean):
        grid = first
    else:
        lo = max(c[x].iloc[0] for c in clean)
        hi = min(c[x].iloc[-1] for c in clean)
        grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    values = np.stack([np.interp(grid, c[x].to_numpy(float), c[y].to_numpy(float)) for c in clean])
    std = values.std(axis=0, ddof=1) if len(values) > 1 else np.full(len(grid), np.nan)
    return grid, values.mean(axis=0), std


def save_figure(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def plot_band(ax, grid, mean, std, colour, label, **line):
    ax.plot(grid, mean, color=colour, label=label, **line)
    if np.isfinite(std).any():
        ax.fill_between(grid, mean - std, mean + std, color=colour, alpha=0.2, linewidth=0)


def _label(method: str, runs: Sequence) -> str:
    return f"{DISPLAY.get(method, method)} (n={len(runs)})"


def sparsification_figure(
    curves: Mapping[str, Sequence[pd.DataFrame]], path: Path, split: str = "test"
) -> Path:
    """Sparsification curves per method (module docs) into ``path``."""
    curves = _usable(curves, ("fraction", "curve", "oracle"))
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    left, right = fig.subplots(1, 2)
    for method, frames in curves.items():
        colour = COLOURS.get(method, "k")
        grid, curve, curve_std = band(frames, "fraction", "curve")
        _, oracle, oracle_std = band(frames, "fraction", "oracle")
        plot_band(left, grid, curve, curve_std, colour, _label(method, frames))
        plot_band(left, grid, oracle, oracle_std, colour, None, linestyle="--", linewidth=0.8)
        gaps = [f.assign(gap=f["curve"] - f["oracle"]) for f in frames]
        plot_band(right, *band(gaps, "fraction", "gap"), colour, _label(method, frames))
    left.set(xlabel="fraction of frames removed (by σ̂², largest first)", ylabel="mean error 1 − IoU")
    left.set_title(f"Sparsification ({split}); dashed = oracle")
    right.set(xlabel="fraction of frames removed", ylabel="curve − oracle")
    right.set_title("Sparsification error (area = AUSE_σ)")
    left.legend(fontsize=8)
    return save_figure(fig, path)


def reliability_bins(frames: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """Per bin (bin_lo, bin_hi) over seeds with count > 0: mean confidence, mean and std (ddof=1)
    of accuracy, n seeds, total count."""
    stacked = pd.concat(frames, ignore_index=True)
    stacked = stacked[stacked["count"] > 0]
    grouped = stacked.groupby(["bin_lo", "bin_hi"], as_index=False)
    return grouped.agg(
        confidence=("confidence", "mean"),
        accuracy=("accuracy", "mean"),
        accuracy_std=("accuracy", "std"),
        n=("accuracy", "count"),
        count=("count", "sum"),
    )


def reliability_figure(tables: Mapping[str, Sequence[pd.DataFrame]], path: Path, split: str = "test") -> Path:
    """Reliability diagrams, one panel per method (module docs), into ``path``."""
    tables = _usable(
        {m: [f[f["count"] > 0] for f in frames] for m, frames in tables.items()}, ("confidence", "accuracy")
    )
    methods = list(tables)
    cols = min(4, len(methods))
    rows = -(-len(methods) // cols)
    fig = Figure(figsize=(3.2 * cols, 3.2 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, sharey=True)).ravel()
    for ax, method in zip(axes, methods, strict=False):
        bins = reliability_bins(tables[method])
        colour = COLOURS.get(method, "k")
        ax.bar(
            bins["bin_lo"],
            bins["accuracy"],
            width=bins["bin_hi"] - bins["bin_lo"],
            align="edge",
            color=colour,
            alpha=0.35,
            edgecolor=colour,
        )
        ax.errorbar(
            bins["confidence"],
            bins["accuracy"],
            yerr=bins["accuracy_std"].fillna(0.0),
            fmt="o",
            color=colour,
            markersize=3,
            capsize=2,
        )
        ax.plot([0, 1], [0, 1], color="0.4", linestyle="--", linewidth=0.8)
        ax.set(xlim=(0, 1), ylim=(0, 1), title=_label(method, tables[method]))
    for ax in axes[len(methods) :]:
        ax.set_axis_off()
    fig.supxlabel(f"confidence ({split})")
    fig.supylabel("accuracy")
    return save_figure(fig, path)


def sigma2_figure(samples: Mapping[str, Sequence[pd.DataFrame]], path: Path, split: str = "val") -> Path:
    """σ̂² by outcome for IR and RGB, pooled over seeds (module docs), into ``path``."""
    samples = _usable({m: [f[f["sigma2"] > 0] for f in frames] for m, frames in samples.items()}, ("sigma2",))
    methods = list(samples)
    fig = Figure(figsize=(5 * len(methods), 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(methods), sharey=False)).ravel()
    for ax, method in zip(axes, methods, strict=True):
        pooled = pd.concat(samples[method], ignore_index=True)
        pooled = pooled[np.isfinite(pooled["sigma2"])]
        failure = (pooled["outcome"] == "failure").to_numpy()
        values = pooled["sigma2"].to_numpy(float)
        edges = np.geomspace(values.min(), values.max() * (1 + 1e-9), SIGMA2_BINS + 1)
        for mask, name, colour in ((~failure, "success", "C2"), (failure, "failure", "C3")):
            k = int(mask.sum())
            if k:
                ax.hist(
                    values[mask], bins=edges, weights=np.full(k, 1.0 / k), alpha=0.5, color=colour,
                    label=f"{name} (n={k})",
                )  # fmt: skip
        ax.set_xscale("log")
        ax.legend(fontsize=8)
        ovl = overlap_coefficient(np.log(values[~failure]), np.log(values[failure]))
        auc = auroc(values, failure)
        ax.set_title(
            f"{DISPLAY.get(method, method)} ({split}, {len(samples[method])} seeds pooled)\n"
            f"OVL {ovl:.3f}, AUROC {auc:.3f}",
            fontsize=9,
        )
        ax.set(xlabel="σ̂² (log scale)", ylabel="fraction of the outcome's frames")
    return save_figure(fig, path)


def theta_figure(sweeps: Mapping[str, Sequence[pd.DataFrame]], path: Path) -> Path:
    """Val Acc against θ_cls per method (mean ± std over seeds) into ``path``."""
    sweeps = _usable(sweeps, ("theta", "acc"))
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    for method, frames in sweeps.items():
        plot_band(
            ax,
            *band(frames, "theta", "acc"),
            COLOURS.get(method, "k"),
            _label(method, frames),
            marker="o",
            markersize=2,
        )
    ax.set(xlabel="θ_cls", ylabel="Acc (val)", title="θ_cls sweep (val)")
    ax.legend(fontsize=8)
    return save_figure(fig, path)
