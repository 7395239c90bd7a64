"""The study's tables (DESIGN.md §5, seed-study.tex) as data: a tidy frame for the CSV and a layout
(columns, blocks of rows of cells; the table model of :mod:`uavfuse.report.layout`) that
:mod:`uavfuse.report.render` writes as Markdown and LaTeX.

Conventions:

- Every number is mean ± std over seeds: std with ddof=1 (NaN with one seed, rendered "± —"); each
  cell keeps its own n = seeds with a finite value (a metric undefined on a seed, e.g. AUROC with
  one class, lowers only that cell's n). Tidy CSVs carry mean, std, n, min, max per cell.
- Bold = best mean per column within a split (per row in tables 5 and 6), compared at display
  precision so ties are all bold. DMS's AP/mAP (ranked by −σ̂², marked †) are never ranked.
- Method order IR, RGB, ABF, DBF, DBF-doc, Naive, Gated, DMS; methods without runs are left out.
- Table 3 leaves out DMS (no fused belief). Tables 4 and 8 and the λ sweep are on val (as in the
  study), table 6 on test; tables 1, 2, 3 and 5 show both splits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from uavfuse.names import EVAL_SPLITS, REPORT_ORDER

from .layout import (
    DISPLAY,
    Block,
    Cell,
    Column,
    Stat,
    Table,
    Text,
    aggregate,
    bold_best,
    ordered_methods,
    unavailable,
)
from .study_reference import PUBLISHED_REFERENCES, REFERENCE_NOTE

SPLIT_LABEL = {"val": "Val.", "test": "Test"}
ALL_ROW = "ALL"
ATTRIBUTE_ROWS = ("TC", "FM", "SV", "LI", "LR", "OV", "OC")
TIER_ROWS = ("TC:easy", "TC:mid", "TC:hard")
ATTRIBUTE_METHODS = ("ir", "rgb", "dbf")
SIZE_BINS = ("small", "medium", "large")
SUBSET_LABEL = {"TC:easy": "TC-Easy", "TC:mid": "TC-Mid", "TC:hard": "TC-Hard"}
NOT_AVAILABLE_ATTRIBUTES = "attribute labels not available for this dataset"
FEW_SEQUENCES = 3
PROTOCOL_CAPTION = (
    "IR and RGB are scored against their own modality's labels; fused methods count the target "
    "present iff present in either modality and score each box against the GT of the modality it "
    "came from."
)


@dataclass(frozen=True)
class Metric:
    """A metric column: run metric name, headers, direction (True = higher is better, None = not
    ranked) and decimals."""

    key: str
    md: str
    tex: str
    higher: bool | None
    digits: int = 3


def _lookup(agg: pd.DataFrame, keys: Sequence[str]) -> dict[tuple, tuple[float, float, int]]:
    cols = [*keys, "mean", "std", "n"]
    return {tuple(r[: len(keys)]): tuple(r[len(keys) :]) for r in agg[cols].itertuples(index=False)}


def _stat(found: dict, key: tuple, **style) -> Stat:
    mean, std, n = found.get(key, (float("nan"), float("nan"), 0))
    return Stat(float(mean), float(std), int(n), **style)


def _num(value: float, spec: str) -> Text:
    return Text("—") if not np.isfinite(value) else Text(format(value, spec))


def _name(method: str) -> Text:
    return Text(DISPLAY.get(method, method))


def _split_method_table(
    metrics: pd.DataFrame,
    *,
    key: str,
    title: str,
    caption: str,
    specs: Sequence[Metric],
    methods: Sequence[str] | None = None,
    dagger: dict[str, set[str]] | None = None,
    groups: dict[str, str] | None = None,
    notes: tuple[str, ...] = (),
    extra_rows: dict[str, tuple[tuple[Cell, ...], ...]] | None = None,
) -> Table:
    """Rows split × method (``methods`` only, if given), columns = ``specs``; ``dagger`` maps
    method → metrics marked †; ``extra_rows[split]`` (model name and one cell per spec) open that
    split's block as its own block (reference rows)."""
    wanted = metrics[metrics["metric"].isin([s.key for s in specs])]
    if methods is not None:
        wanted = wanted[wanted["fusion"].isin(methods)]
    if wanted.empty:
        return unavailable(key, title, "no FINISHED eval runs with these metrics")
    agg = aggregate(wanted, ["split", "fusion", "metric"])
    found = _lookup(agg, ["split", "fusion", "metric"])
    dagger = dagger or {}
    blocks = []
    for split in [s for s in EVAL_SPLITS if s in set(agg["split"])]:
        rows_methods = ordered_methods(agg.loc[agg["split"] == split, "fusion"].unique())
        columns = []
        for spec in specs:
            cells = [
                _stat(
                    found,
                    (split, m, spec.key),
                    digits=spec.digits,
                    mark="dagger" if spec.key in dagger.get(m, ()) else "",
                )
                for m in rows_methods
            ]
            columns.append(bold_best(cells, spec.higher))
        label = Text(SPLIT_LABEL.get(split, split))
        extra = (extra_rows or {}).get(split, ())
        if extra:
            blocks.append(Block(tuple((label if i == 0 else Text(""), *r) for i, r in enumerate(extra))))
        rows = tuple(
            (label if i == 0 and not extra else Text(""), _name(m), *(col[i] for col in columns))
            for i, m in enumerate(rows_methods)
        )
        blocks.append(Block(rows))
    groups = groups or {}
    header = (
        Column("Split", "Split", "l"),
        Column("Model", "Model", "l"),
        *(Column(s.md, s.tex, "c", groups.get(s.key, "")) for s in specs),
    )
    tidy = agg.rename(columns={"fusion": "method"})
    return Table(key, title, caption, tidy, header, tuple(blocks), notes)


DETECTION_METRICS = (
    Metric("ap50", "AP@0.5 ↑", r"AP@0.5 $\uparrow$", True),
    Metric("map", "mAP ↑", r"mAP $\uparrow$", True),
    Metric("miou", "mIoU ↑", r"mIoU $\uparrow$", True),
    Metric("acc", "Acc ↑", r"Acc $\uparrow$", True),
    Metric("ause", "AUSE_σ ↓", r"AUSE$_\sigma$ $\downarrow$", False, 4),
)


def acc_caption(acc_variant: str) -> str:
    """The caption sentence every table with Acc carries."""
    return f"Acc variant: {acc_variant or 'unknown'}."


def _reference_rows(specs: Sequence[Metric]) -> tuple[tuple[Cell, ...], ...]:
    return tuple(
        (
            Text(f"{name} ({REFERENCE_NOTE})"),
            *(Text(f"{value:.3f}") if s.key == "acc" else Text("—") for s in specs),
        )
        for name, value in PUBLISHED_REFERENCES.items()
    )


def detection_table(
    metrics: pd.DataFrame, acc_variant: str, setting: str = "λ = 1, encoding vacuous"
) -> Table:
    """Table 1: AP@0.5, mAP, mIoU, Acc, AUSE_σ per method, val and test, at the study's setting, with
    the published EDTC / EDTC* Acc as reference rows on test."""
    table = _split_method_table(
        metrics,
        key="tab1_detection",
        title="Table 1 — Detection",
        caption=f"Localisation performance ({setting}; mean ± std over seeds). {acc_caption(acc_variant)} "
        f"{PROTOCOL_CAPTION} Bold = best per split. EDTC / EDTC* are the published thermal-only "
        "detect-track Acc (test), under another protocol.",
        specs=DETECTION_METRICS,
        dagger={"dms": {"ap50", "map"}},
        notes=(
            "† DMS produces no fused belief; its detections are ranked by −σ̂² rather than the Dirichlet "
            "expected probability, so its AP and mAP are not rank-comparable and are not ranked.",
        ),
        extra_rows={"test": _reference_rows(DETECTION_METRICS)},
    )
    if not table.available:
        return table
    published = pd.DataFrame(
        [
            {"split": "test", "method": name, "metric": "acc", "mean": value, "source": REFERENCE_NOTE}
            for name, value in PUBLISHED_REFERENCES.items()
        ]
    )
    return replace(
        table, tidy=pd.concat([table.tidy.assign(source="measured"), published], ignore_index=True)
    )


COMMON_METRICS = (
    Metric("common_ap50", "AP@0.5 ↑", r"AP@0.5 $\uparrow$", True),
    Metric("common_miou", "mIoU ↑", r"mIoU $\uparrow$", True),
    Metric("common_acc", "Acc ↑", r"Acc $\uparrow$", True),
)
COMMON_CAPTION = (
    "Every method, single or fused, scored on the common ground truth: the target is present iff present "
    "in either modality, and a box is scored against the GT of the modality it came from (IoU 0 where that "
    "modality marks the target absent), so fused − single is read on one set of frames and labels."
)


def common_truth_table(
    metrics: pd.DataFrame, acc_variant: str, setting: str = "λ = 1, encoding vacuous"
) -> Table:
    """Table 1's AP@0.5, mIoU and Acc with every method on the common ground truth (val, test)."""
    return _split_method_table(
        metrics,
        key="common_ground_truth",
        title="Detection on the common ground truth (either modality's labels for every method)",
        caption=f"{COMMON_CAPTION} {setting}; mean ± std over seeds. {acc_caption(acc_variant)} Bold = best "
        "per split.",
        specs=COMMON_METRICS,
        dagger={"dms": {"common_ap50"}},
        notes=("† DMS ranks by −σ̂²: its AP is not rank-comparable and is not ranked.",),
    )


def encoding_table(metrics: pd.DataFrame, acc_variant: str) -> Table:
    """Every method under every logged opinion encoding, with Table 1's metrics (λ = 1)."""
    key, title = "encoding_comparison", "Opinion encodings (vacuous vs objectness)"
    wanted = metrics[metrics["metric"].isin([s.key for s in DETECTION_METRICS])]
    if wanted["encoding"].nunique() < 2:
        return unavailable(key, title, "fewer than two opinion encodings logged")
    agg = aggregate(wanted, ["split", "fusion", "encoding", "metric"])
    found = _lookup(agg, ["split", "fusion", "encoding", "metric"])
    encodings = sorted(agg["encoding"].unique(), key=lambda e: (e != "vacuous", e))
    blocks = []
    for split in [s for s in EVAL_SPLITS if s in set(agg["split"])]:
        rows = []
        for i, m in enumerate(ordered_methods(agg.loc[agg["split"] == split, "fusion"].unique())):
            for j, enc in enumerate(encodings):
                rows.append(
                    (
                        Text(SPLIT_LABEL.get(split, split) if i == j == 0 else ""),
                        _name(m) if j == 0 else Text(""),
                        Text(enc),
                        *(
                            _stat(
                                found,
                                (split, m, enc, s.key),
                                digits=s.digits,
                                mark="dagger" if m == "dms" and s.key in ("ap50", "map") else "",
                            )
                            for s in DETECTION_METRICS
                        ),
                    )
                )
        blocks.append(Block(tuple(rows)))
    columns = (
        Column("Split", "Split", "l"),
        Column("Model", "Model", "l"),
        Column("Encoding", "Encoding", "l"),
        *(Column(s.md, s.tex) for s in DETECTION_METRICS),
    )
    caption = (
        "Table 1's metrics under each opinion encoding (λ = 1; mean ± std over seeds). objectness moves "
        f"(1 − o)·b_uav of a detecting stream into background belief. {acc_caption(acc_variant)} "
        f"{PROTOCOL_CAPTION}"
    )
    return Table(key, title, caption, agg.rename(columns={"fusion": "method"}), columns, tuple(blocks))


PRESENCE_METRICS = (
    Metric("precision", "Prec ↑", r"Prec $\uparrow$", True, 4),
    Metric("recall", "Recall ↑", r"Recall $\uparrow$", True, 4),
    Metric("specificity", "Spec ↑", r"Spec $\uparrow$", True, 4),
    Metric("balanced_accuracy", "BalAcc ↑", r"BalAcc $\uparrow$", True, 4),
    Metric("ece", "ECE ↓", r"ECE $\downarrow$", False, 4),
    Metric("auroc_cls", "AUROC ↑", r"AUROC $\uparrow$", True, 4),
)


def presence_table(metrics: pd.DataFrame) -> Table:
    """Table 3: presence discrimination and uncertainty quality per method (not DMS), per split."""
    group = {m.key: "Presence discrimination" for m in PRESENCE_METRICS[:4]}
    group.update(ece="Uncertainty quality", auroc_cls="Uncertainty quality")
    return _split_method_table(
        metrics,
        key="tab3_presence",
        title="Table 3 — Presence discrimination and uncertainty quality",
        caption="Fused-belief quality, independent of the box output; DMS has no fused belief. "
        f"{PROTOCOL_CAPTION} ECE: top-label, the predicted class is uav iff b(uav) > b(bg) (a vacuous "
        "frame predicts background). Bold = best per column within each split.",
        specs=PRESENCE_METRICS,
        methods=[m for m in REPORT_ORDER if m != "dms"],
        groups=group,
    )


def _per_seed(metrics: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """One value per seed and ``keys``: the mean over that seed's runs (e.g. the method-independent
    conflict taxonomy, logged identically on every run)."""
    return metrics.groupby(["seed", *keys], sort=False, as_index=False)["value"].mean()


SITUATIONS = (("Both streams detect", "both"), ("One stream detects", "one"), ("Neither detects", "neither"))


def conflict_table(metrics: pd.DataFrame, split: str = "test") -> Table:
    """Table 2 (``split``, the study's test): per situation the share of frames where both / one /
    neither stream detect as a range over seeds (min–max), and the largest conflict C over that
    situation's frames and every seed."""
    key, title = "tab2_conflict", "Table 2 — Conflict taxonomy"
    names = [f"share_{s}" for _, s in SITUATIONS] + [f"max_conflict_{s}" for _, s in SITUATIONS]
    wanted = metrics[(metrics["split"] == split) & metrics["metric"].isin(names)]
    if wanted.empty:
        return unavailable(key, title, f"no conflict-taxonomy metrics logged on {split}")
    per_seed = _per_seed(wanted, ["metric"])
    rows, tidy = [], []
    for label, situation in SITUATIONS:
        share = per_seed.loc[per_seed["metric"] == f"share_{situation}", "value"].to_numpy(float)
        conflict = per_seed.loc[per_seed["metric"] == f"max_conflict_{situation}", "value"].to_numpy(float)
        lo, hi = (share.min(), share.max()) if share.size else (np.nan, np.nan)
        top = conflict.max() if conflict.size else np.nan
        share_text = "—" if not share.size else f"{100 * lo:.1f}–{100 * hi:.1f}%"
        conflict_text = "—" if not np.isfinite(top) else "0" if top == 0 else f"≤ {top:.1e}"
        rows.append((Text(label), Text(share_text), Text(conflict_text)))
        tidy.append(
            {"split": split, "situation": situation, "share_min": lo, "share_max": hi,
             "max_conflict": top, "seeds": int(share.size)}
        )  # fmt: skip
    columns = (
        Column("Situation", "Situation", "l"),
        Column("Share of frames", "Share of frames"),
        Column("Conflict C", r"Conflict $C$"),
    )
    caption = (
        f"Frame taxonomy and inter-modality conflict C = Σ_{{j≠k}} b^rgb_j b^ir_k of the per-stream beliefs "
        f"entering fusion ({split} split; shares as the range over seeds, C as the maximum over the "
        "situation's frames and every seed). C is 0 whenever one stream is vacuous."
    )
    return Table(key, title, caption, pd.DataFrame(tidy), columns, (Block(tuple(rows)),))


def _effect(flags: np.ndarray) -> str:
    k, n = int((flags >= 0.5).sum()), len(flags)
    return "—" if n == 0 else "inert" if k == 0 else "active" if k == n else f"active in {k}/{n} seeds"


def theta_table(metrics: pd.DataFrame, split: str = "val") -> Table:
    """Table 4: calibrated θ_cls, median / max gate signal on gate-eligible frames, and whether the gate
    is inert or active over the whole θ grid (and at θ*)."""
    key, title = "tab4_theta_sweep", "Table 4 — θ_cls sweep"
    names = ("theta_cls", "gate_median_signal", "gate_max_signal", "gate_active", "gate_active_grid")
    wanted = metrics[(metrics["split"] == split) & metrics["metric"].isin(names)]
    if wanted.empty:
        return unavailable(key, title, f"no gate metrics logged on {split}")
    agg = aggregate(wanted, ["fusion", "metric"])
    found = _lookup(agg, ["fusion", "metric"])

    def flags(method: str, name: str) -> np.ndarray:
        rows = wanted[(wanted["fusion"] == method) & (wanted["metric"] == name)]
        return rows["value"].to_numpy(float)

    rows = [
        (
            _name(m),
            _stat(found, (m, "gate_median_signal")),
            _stat(found, (m, "gate_max_signal")),
            Text(_effect(flags(m, "gate_active_grid"))),
            _stat(found, (m, "theta_cls"), digits=2),
            Text(_effect(flags(m, "gate_active"))),
        )
        for m in ordered_methods(agg["fusion"].unique())
    ]
    columns = (
        Column("Model", "Model", "l"),
        Column("median gate signal", r"median gate signal"),
        Column("max gate signal", r"max gate signal"),
        Column("θ_cls effect (grid)", r"$\theta_{\mathrm{cls}}$ effect (grid)"),
        Column("θ*_cls", r"$\theta^\star_{\mathrm{cls}}$"),
        Column("effect at θ*", r"effect at $\theta^\star$"),
    )
    caption = (
        f"θ_cls calibration ({split}). Gate signal = u_fused (1 − b_fused(uav) for Naive/Gated) on gate-"
        "eligible frames (a box and b(uav) > b(bg)). Effect over the grid: inert = at no θ of {0.05, …, "
        "0.95} does the gate reject a gate-eligible frame (the gate ≡ argmax b_fused); active = it does "
        "at some θ. θ* = the calibrated θ; effect at θ* = whether the calibrated gate rejects one."
    )
    return Table(
        key, title, caption, agg.rename(columns={"fusion": "method"}), columns, (Block(tuple(rows)),)
    )


def failure_table(metrics: pd.DataFrame) -> Table:
    """Table 5: failure-detection AUROC of u_fused and σ̂² per method, val and test (bold per row)."""
    key, title = "tab5_failure_auroc", "Table 5 — Failure-detection AUROC"
    names = ("auroc_fail_u", "auroc_fail_sigma2")
    wanted = metrics[metrics["metric"].isin(names)]
    if wanted.empty:
        return unavailable(key, title, "no failure-detection AUROC logged")
    agg = aggregate(wanted, ["split", "fusion", "metric"])
    found = _lookup(agg, ["split", "fusion", "metric"])
    splits = [s for s in EVAL_SPLITS if s in set(agg["split"])]
    methods = ordered_methods(agg["fusion"].unique())
    blocks = []
    for part in ([m for m in methods if m in ("ir", "rgb")], [m for m in methods if m not in ("ir", "rgb")]):
        rows = []
        for m in part:
            cells: list[Cell] = [_name(m)]
            for split in splits:
                cells += bold_best([_stat(found, (split, m, name)) for name in names], True)
            rows.append(tuple(cells))
        if rows:
            blocks.append(Block(tuple(rows)))
    columns = [Column("Model", "Model", "l")]
    for split in splits:
        group = "Validation" if split == "val" else "Test"
        columns += [
            Column("u_fused", r"$u_{\text{fused}}$", "c", group),
            Column("σ̂²", r"$\hat{\sigma}^2$", "c", group),
        ]
    caption = (
        "Failure-detection AUROC ↑ on the validation split (the study's), test as an extra column group; "
        "present frames with argmax = UAV (failure = IoU < 0.5). Bold = the higher signal per model and "
        "split."
    )
    return Table(key, title, caption, agg.rename(columns={"fusion": "method"}), tuple(columns), tuple(blocks))


ATTRIBUTE_METRICS = (
    Metric("acc", "Acc ↑", r"Acc $\uparrow$", True),
    Metric("ece", "ECE ↓", r"ECE $\downarrow$", False),
    Metric("rho_u_iou", "ρ(u, IoU) ↓", r"$\rho(u,\mathrm{IoU})$ $\downarrow$", False),
    Metric("mean_u", "mean u (diag.)", r"$\bar{u}$ (diag.)", None),
)


def attribute_table(stacked: pd.DataFrame | None, acc_variant: str, split: str = "test") -> Table:
    """Table 6 from the stacked ``tables/attributes_<split>.csv`` of IR, RGB and DBF runs (columns
    index = subset, sequences, frames, acc, ece, rho_u_iou, mean_u, seed, fusion): ``ALL``, the
    attribute flags, the TC tiers, each with its number of sequences; a subset with fewer than
    :data:`FEW_SEQUENCES` sequences is marked ``*``. None or empty → the "not available" table."""
    key, title = "tab6_attributes", "Table 6 — Attribute robustness"
    if stacked is None or stacked.empty:
        return unavailable(key, title, NOT_AVAILABLE_ATTRIBUTES)
    names = [m.key for m in ATTRIBUTE_METRICS]
    long = stacked.melt(id_vars=["index", "fusion", "seed"], value_vars=names, var_name="metric")
    agg = aggregate(long, ["index", "fusion", "metric"])
    found = _lookup(agg, ["index", "fusion", "metric"])
    sequences = stacked.groupby("index")["sequences"].max()
    subsets = list(stacked["index"].unique())
    head = [s for s in (ALL_ROW, *ATTRIBUTE_ROWS) if s in subsets]
    flags = head + [s for s in subsets if s not in head and s not in TIER_ROWS]
    tiers = [s for s in TIER_ROWS if s in subsets]
    few = [s for s in subsets if sequences.get(s, 0) < FEW_SEQUENCES]

    def row(subset: str) -> tuple[Cell, ...]:
        label = SUBSET_LABEL.get(subset, subset) + ("*" if subset in few else "")
        cells: list[Cell] = [Text(label), _num(sequences.get(subset, np.nan), ".0f")]
        for spec in ATTRIBUTE_METRICS:
            group = [_stat(found, (subset, m, spec.key), digits=spec.digits) for m in ATTRIBUTE_METHODS]
            cells += bold_best(group, spec.higher)
        return tuple(cells)

    blocks = [Block(tuple(row(s) for s in flags))] if flags else []
    if tiers:
        blocks.append(Block(tuple(row(s) for s in tiers), "Thermal crossover by difficulty"))
    columns = [Column("Attr", "Attr", "l"), Column("seqs", "seqs", "r")]
    for spec in ATTRIBUTE_METRICS:
        columns += [Column(DISPLAY[m], DISPLAY[m], "c", spec.md, spec.tex) for m in ATTRIBUTE_METHODS]
    caption = (
        f"Attribute-based robustness ({split}); seqs = the number of {split} sequences with the attribute. "
        "ρ = Spearman correlation of per-frame u_fused and IoU (more negative = uncertainty tracks "
        "failure better); mean u is a diagnostic, not ranked. Bold = best per row within each scored "
        f"group. {acc_caption(acc_variant)}"
    )
    notes = (
        (f"* fewer than {FEW_SEQUENCES} sequences ({', '.join(SUBSET_LABEL.get(s, s) for s in few)}): "
         "high-variance, indicative only.",)
        if few
        else ()
    )  # fmt: skip
    tidy = agg.rename(columns={"index": "subset", "fusion": "method"})
    tidy["sequences"] = tidy["subset"].map(sequences).astype(int)
    tidy["few_sequences"] = tidy["sequences"] < FEW_SEQUENCES
    return Table(key, title, caption, tidy, tuple(columns), tuple(blocks), notes)


def efficiency_table(bench: pd.DataFrame | None, tags: dict[str, str], metrics: pd.DataFrame) -> Table:
    """Table 7: params and GFLOPs (the newest FINISHED bench run, tidy method, metric, value), FPS on
    val and test as mean ± std over seeds (the eval runs' ``<split>/fps``), and the bench's batch-1
    and throughput FPS."""
    key, title = "tab7_efficiency", "Table 7 — Efficiency"
    fps = metrics[metrics["metric"] == "fps"]
    per = (
        bench[bench["method"] != ""].pivot_table(index="method", columns="metric", values="value")
        if bench is not None
        else pd.DataFrame()
    )
    if per.empty and fps.empty:
        return unavailable(key, title, "no FINISHED efficiency (kind=bench) run and no FPS logged")
    agg = aggregate(fps, ["split", "fusion"]) if not fps.empty else pd.DataFrame()
    found = _lookup(agg, ["split", "fusion"]) if not fps.empty else {}
    hw = tags.get("input_hw") or "unknown"

    def get(m: str, name: str) -> float:
        return float(per.at[m, name]) if m in per.index and name in per.columns else float("nan")

    methods = ordered_methods(set(per.index) | set(fps["fusion"]))
    rows = tuple(
        (
            _name(m),
            _num(get(m, "params") / 1e6, ".2f"),
            _num(get(m, "gflops"), ".2f"),
            *(_stat(found, (split, m), digits=1) for split in EVAL_SPLITS),
            _num(get(m, "fps_latency"), ".1f"),
            _num(get(m, "fps_throughput"), ".1f"),
        )
        for m in methods
    )
    columns = (
        Column("Model", "Model", "l"),
        Column("Params (M)", "Params (M)", "r"),
        Column(f"GFLOPs @ {hw}", f"GFLOPs @ {hw}", "r"),
        *(Column(f"FPS ({s})", f"FPS ({s})", "c") for s in EVAL_SPLITS),
        Column("FPS (batch 1)", "FPS (batch 1)", "r"),
        Column("FPS (throughput)", "FPS (throughput)", "r"),
    )
    notes = []
    if bench is not None:
        scalars = bench[bench["method"] == ""].set_index("metric")["value"]
        notes.append(
            f"device: {tags.get('device') or 'unknown'}; input H×W = {hw}; bench run {tags.get('run_id')}."
        )
        notes += [
            f"{name} = {scalars[name]:.3f}"
            for name in ("dual_single_ratio", "fusion_time_share")
            if name in scalars
        ]
    caption = (
        "Computational efficiency. Params and GFLOPs (= 2 × MACs at the stated input) are deterministic. "
        "FPS (val / test): mean ± std over seeds, each seed's detectors timed over every frame of that "
        "split as its records were inferred (frame decoding, letterbox, forward at the inference batch "
        "size, post-processing; in the CPU demo two streams are inferred side by side, one thread each), "
        "fused = both streams one after the other plus the method's fusion. FPS (batch 1 / throughput): "
        "the bench run, end to end on one seed."
    )
    tidy = pd.concat(
        [
            (bench if bench is not None else pd.DataFrame()).assign(
                device=tags.get("device", ""), input_hw=hw
            ),
            agg.rename(columns={"fusion": "method"}).assign(metric="fps"),
        ],
        ignore_index=True,
    )
    return Table(key, title, caption, tidy, columns, (Block(rows),), tuple(notes))


SIZE_VALUES = (
    "size_lo",
    "size_hi",
    "successes",
    "failures",
    "sigma2_success",
    "sigma2_failure",
    "ovl",
    "auroc",
)


def sigma2_size_table(stacked: pd.DataFrame | None, split: str = "val") -> Table:
    """Table 8 from the stacked ``tables/sigma2_size_<split>.csv`` of IR and RGB runs (columns index =
    bin, :data:`SIZE_VALUES`, seed, fusion); adds the per-seed IR − RGB difference of OVL and AUROC."""
    key, title = "tab8_sigma2_size", "Table 8 — Size-stratified σ̂² discriminability"
    if stacked is None or stacked.empty:
        return unavailable(key, title, f"no size-stratified σ̂² tables logged on {split}")
    long = stacked.melt(id_vars=["index", "fusion", "seed"], value_vars=list(SIZE_VALUES), var_name="metric")
    diff = (
        long[long["metric"].isin(["ovl", "auroc"])]
        .pivot_table(index=["index", "seed", "metric"], columns="fusion", values="value")
        .reindex(columns=["ir", "rgb"])
    )
    diff = (diff["ir"] - diff["rgb"]).rename("value").reset_index().assign(fusion="ir-rgb")
    long = pd.concat([long, diff], ignore_index=True)
    agg = aggregate(long, ["fusion", "index", "metric"])
    found = _lookup(agg, ["fusion", "index", "metric"])
    totals = stacked.groupby(["fusion", "index"])[["successes", "failures"]].sum()
    blocks = []
    for m in [x for x in ("ir", "rgb") if x in set(stacked["fusion"])]:
        rows = []
        for i, b in enumerate([b for b in SIZE_BINS if (m, b) in totals.index]):
            successes, failures = totals.loc[(m, b)]
            lo, hi = (1e3 * found.get((m, b, name), (np.nan,))[0] for name in ("size_lo", "size_hi"))
            rows.append(
                (
                    Text(DISPLAY[m] if i == 0 else ""),
                    Text(b),
                    Text(f"{lo:.3g}–{hi:.3g}"),
                    Text(str(int(successes))),
                    Text(str(int(failures))),
                    _stat(found, (m, b, "sigma2_success")),
                    _stat(found, (m, b, "sigma2_failure")),
                    _stat(found, (m, b, "ovl")),
                    _stat(found, (m, b, "auroc")),
                )
            )
        blocks.append(Block(tuple(rows)))
    gap = [b for b in SIZE_BINS if ("ir-rgb", b, "ovl") in found or ("ir-rgb", b, "auroc") in found]
    if gap:
        dash = Text("")
        rows = tuple(
            (
                Text("IR − RGB" if i == 0 else ""),
                Text(b),
                *(dash,) * 5,
                _stat(found, ("ir-rgb", b, "ovl")),
                _stat(found, ("ir-rgb", b, "auroc")),
            )
            for i, b in enumerate(gap)
        )
        blocks.append(Block(rows))
    columns = (
        Column("Modality", "Modality", "l"),
        Column("Bin", "Bin", "l"),
        Column("Size range (×10⁻³)", r"Size range ($\times 10^{-3}$)", "c"),
        Column("n_succ (Σ seeds)", r"$n_{\text{succ}}$ ($\Sigma$ seeds)", "r"),
        Column("n_fail (Σ seeds)", r"$n_{\text{fail}}$ ($\Sigma$ seeds)", "r"),
        Column("mean σ̂² succ", r"$\bar{\sigma}^2_{\text{succ}}$"),
        Column("mean σ̂² fail", r"$\bar{\sigma}^2_{\text{fail}}$"),
        Column("OVL", "OVL", "c"),
        Column("AUROC", "AUROC", "c"),
    )
    caption = (
        f"Target-size-stratified discriminability of σ̂² ({split}) on detected present frames with IoU > 0 "
        "(success: IoU ≥ 0.5, failure: 0 < IoU < 0.5). Three equal-count bins of the normalised predicted "
        "box area w·h / frame area per modality and seed (size range = mean bin edges over seeds); mean σ̂² "
        "of successes and failures; OVL of log σ̂² between them (1 = indistinguishable); AUROC of σ̂² as "
        "failure predictor; IR − RGB = per-seed difference."
    )
    tidy = agg.rename(columns={"fusion": "modality", "index": "bin"})
    return Table(key, title, caption, tidy, columns, tuple(blocks))


LAMBDA_METRICS = (*DETECTION_METRICS, PRESENCE_METRICS[4], PRESENCE_METRICS[5])


def lambda_table(metrics: pd.DataFrame, acc_variant: str, split: str = "val") -> Table:
    """λ sweep: DBF / DBF-doc metrics per λ on ``split`` (``metrics`` tidy with a lambda column)."""
    key, title = "lambda_sweep", "λ sweep (DBF)"
    keys = [m.key for m in LAMBDA_METRICS]
    wanted = metrics[
        (metrics["split"] == split)
        & metrics["fusion"].isin(["dbf", "dbf_doc"])
        & metrics["metric"].isin(keys)
    ]
    counts = wanted.groupby("fusion")["lambda"].nunique()
    if counts.empty or counts.max() < 2:
        return unavailable(key, title, "fewer than two λ values logged for DBF")
    agg = aggregate(wanted, ["fusion", "lambda", "metric"])
    found = _lookup(agg, ["fusion", "lambda", "metric"])
    blocks = []
    for m in ordered_methods(agg["fusion"].unique()):
        lams = sorted(agg.loc[agg["fusion"] == m, "lambda"].unique(), key=float)
        rows = tuple(
            (
                Text(DISPLAY[m] if i == 0 else ""),
                Text(f"{float(lam):g}"),
                *(_stat(found, (m, lam, s.key), digits=s.digits) for s in LAMBDA_METRICS),
            )
            for i, lam in enumerate(lams)
        )
        blocks.append(Block(rows))
    columns = (
        Column("Model", "Model", "l"),
        Column("λ", r"$\lambda$", "r"),
        *(Column(s.md, s.tex) for s in LAMBDA_METRICS),
    )
    caption = f"DBF discount exponent λ sweep ({split}; mean ± std over seeds). {acc_caption(acc_variant)}"
    tidy = agg.rename(columns={"fusion": "method"})
    return Table(key, title, caption, tidy, columns, tuple(blocks))
