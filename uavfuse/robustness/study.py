"""The robustness study (``task: robustness``, ``make run EXP=robustness``): the main job's detectors under
controlled degradation, every method evaluated per condition, a report in ``robustness.out``.

Steps: the conditions of ``degrade`` (:mod:`uavfuse.robustness.conditions`); per seed the main job's
artifacts, read-only (:mod:`uavfuse.robustness.records`); the corrupted streams' records, built in
``robustness.workers`` processes; θ_cls per setting calibrated on the clean val split; every setting's
metrics per (seed, condition) on the ``robustness.split`` frames (every ``frame_stride``-th record
frame; :mod:`uavfuse.robustness.evaluate`); the N-view section (``robustness.extra_view``); tables,
figures and ``findings.md`` written into a temporary folder that replaces ``out`` only when complete; an
MLflow run (``kind=robustness``) under the study's parent run holding the report.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from uavfuse.console import ProgressLine, say
from uavfuse.errors import ConfigError
from uavfuse.evidential import ENCODINGS
from uavfuse.fusion.methods import METHODS, stream_conflict
from uavfuse.report.render import write_table
from uavfuse.robustness import figures
from uavfuse.robustness.conditions import Condition, conditions, parse_corruption
from uavfuse.robustness.evaluate import (
    Setting,
    both_detect,
    calibrated_thetas,
    condition_rows,
    decision_correct,
    method_output,
    settings,
)
from uavfuse.robustness.findings import findings
from uavfuse.robustness.records import (
    CorruptedStream,
    SeedInputs,
    condition_streams,
    corrupted_records,
    paired_views,
    trained_inputs,
)
from uavfuse.robustness.tables import (
    paired_table,
    paired_tidy,
    robustness_table,
    robustness_tidy,
    views_table,
)
from uavfuse.staging import staged_dir
from uavfuse.study.driver import check_dataset, log_report_run
from uavfuse.study.evaluations import dataset_kind
from uavfuse.study.inference import records_stride
from uavfuse.study.networks import load_gate
from uavfuse.study.training import parse_settings

FIGURE_LAMBDA = 1.0  # DBF methods' λ in the figures and the N-view section: the λ the others run at
UNCERTAINTY_METHODS = ("abf", "dbf", "dbf_doc")


@dataclass(frozen=True)
class RobustnessResult:
    """Where the report went, and what it holds."""

    out_dir: Path
    tables: tuple[str, ...]
    figures: tuple[Path, ...]
    run_id: str | None

    def summary(self) -> str:
        return (
            f"robustness report: {self.out_dir / 'findings.md'}\n  tables {', '.join(self.tables)}\n"
            f"  figures {', '.join(p.name for p in self.figures)}"
        )


def _check(cfg: DictConfig) -> None:
    rb = cfg.robustness
    if rb.split not in ("val", "test"):
        raise ConfigError(f"robustness.split must be val or test, got {rb.split!r}")
    if isinstance(rb.frame_stride, bool) or int(rb.frame_stride) < 1:
        raise ConfigError(f"robustness.frame_stride must be an int >= 1, got {rb.frame_stride!r}")
    unknown = sorted(set(rb.methods) - set(METHODS)) + sorted(set(rb.encodings) - set(ENCODINGS))
    if unknown or not rb.methods or not rb.encodings:
        raise ConfigError(f"robustness: unknown or no methods/encodings {unknown}; methods {METHODS}")
    if "abf" not in rb.methods:
        raise ConfigError("robustness.methods must include abf: the paired comparison is against it")
    if rb.extra_view.modality not in cfg.modalities:
        raise ConfigError(
            f"robustness.extra_view.modality: {rb.extra_view.modality!r} is not a study modality"
        )


def _extra_streams(cfg: DictConfig, seed: int) -> list[CorruptedStream]:
    view = cfg.robustness.extra_view
    scope, name = parse_corruption(view.corruption, "robustness.extra_view.corruption")
    degradation = Condition(scope, name, int(view.severity)).degradation(seed)
    if not degradation.touches(view.modality):
        raise ConfigError(
            f"robustness.extra_view: {view.corruption} does not change the {view.modality} frames"
        )
    return [CorruptedStream(seed, view.modality, split, degradation, view.name) for split in ("val", "test")]


def _tag(rows: list[dict], **head) -> list[dict]:
    return [{**head, **row} for row in rows]


def _evaluate_seed(cfg, inputs: SeedInputs, conds, artifacts, chosen, stride, keep):
    """Seed-level metric rows of every condition, the C samples (vacuous) and the N-view rows."""
    rb = cfg.robustness
    gates = {e: load_gate(a) for e, a in inputs.gates.items()}
    variant = cfg.eval.acc_variant
    thetas = calibrated_thetas(paired_views(inputs.clean["val"], {}, 1), chosen, gates, variant)
    clean = inputs.clean[rb.split]
    rows, conflicts = [], {}
    for condition in conds:
        streams = condition_streams(condition, inputs.seed, cfg.modalities, rb.split)
        paired = paired_views(clean, {s.view: artifacts[s] for s in streams}, stride)
        head = {
            "seed": inputs.seed,
            "corruption": condition.name,
            "modality": condition.scope,
            "severity": condition.severity,
            "split": rb.split,
        }
        c = {encoding: stream_conflict(paired, encoding) for encoding in rb.encodings}
        rows += _tag(condition_rows(paired, thetas, gates, variant, c), **head)
        both = both_detect(paired)
        for encoding, values in c.items():
            conflicts[(encoding, condition.scope, condition.name, condition.severity)] = values[both]
        keep[(inputs.seed, condition)] = (paired, thetas)
    extra = {s.split: s for s in _extra_streams(cfg, inputs.seed)}
    chosen_views = [Setting(m, e, FIGURE_LAMBDA) for m in rb.view_methods for e in rb.encodings]
    view_rows = []
    for label, added in (("2 streams", ()), (f"3 views (+{rb.extra_view.name})", tuple(extra.values()))):
        by_split = {s.split: {s.view: artifacts[s]} for s in added}
        val = paired_views(inputs.clean["val"], by_split.get("val", {}), stride)
        test = paired_views(clean, by_split.get(rb.split, {}), stride)
        view_thetas = calibrated_thetas(val, chosen_views, gates, variant)
        c = {encoding: stream_conflict(test, encoding) for encoding in rb.encodings}
        view_rows += _tag(condition_rows(test, view_thetas, gates, variant, c), seed=inputs.seed, views=label)
    return rows, conflicts, view_rows


def _uncertainty_samples(keep, tidy: pd.DataFrame):
    """(title, {method: (u, correct)}) under the strongest conflict: the (condition, encoding) with the
    largest mean C p99 (the largest max C where no stream pair ever detects together)."""
    abf = tidy[tidy.method == "abf"].dropna(subset=["mean"])
    by = "conflict_p99" if (abf.metric == "conflict_p99").any() else "conflict_max"
    c = abf[abf.metric == by]
    c = c[c.severity > 0] if (c.severity > 0).any() else c
    top = c.loc[c["mean"].idxmax()]
    condition = Condition(top.modality, top.corruption, int(top.severity))
    samples = {}
    for method in UNCERTAINTY_METHODS:
        u, correct = [], []
        for (_, cond), (paired, thetas) in keep.items():
            if cond != condition:
                continue
            setting = Setting(method, top.encoding, FIGURE_LAMBDA)
            out = method_output(paired, setting, {})
            u.append(out.uncertainty)
            correct.append(decision_correct(out, paired, thetas[setting]))
        samples[method] = (np.concatenate(u), np.concatenate(correct))
    title = (
        f"u_fused of right and wrong decisions under {top.modality}/{top.corruption} s{int(top.severity)} "
        f"(largest {by.replace('conflict_', 'C ')} = {top['mean']:.3g}; {top.encoding}, "
        f"λ = {FIGURE_LAMBDA:g})"
    )
    return title, samples


def _write_report(
    out: Path, tidy, paired, views, conflicts, keep, about
) -> tuple[tuple[str, ...], tuple[Path, ...]]:
    with staged_dir(out) as tmp:
        tables = [
            robustness_table(tidy, (f"Frames: {about['frames']}.",)),
            paired_table(paired),
            views_table(views),
        ]
        for table in tables:
            write_table(table, tmp / "tables")
        figure_dir = tmp / "figures"
        drawn = [
            figures.acc_figure(tidy, encoding, FIGURE_LAMBDA, figure_dir / f"acc_severity_{encoding}.png")
            for encoding in dict.fromkeys(tidy.encoding)
        ]
        for encoding in dict.fromkeys(key[0] for key in conflicts):
            of_encoding = {key[1:]: c for key, c in conflicts.items() if key[0] == encoding}
            path = figure_dir / f"conflict_distribution_{encoding}.png"
            drawn.append(figures.conflict_figure(of_encoding, encoding, path))
        title, u_samples = _uncertainty_samples(keep, tidy)
        drawn.append(figures.uncertainty_figure(u_samples, title, figure_dir / "u_fused_right_wrong.png"))
        (tmp / "findings.md").write_text(
            findings(tidy, paired, views_table(views).tidy, about), encoding="utf-8"
        )
    return tuple(t.key for t in tables), tuple(out / "figures" / p.name for p in drawn)


def run_robustness(cfg: DictConfig) -> RobustnessResult:
    """The robustness study of ``cfg`` (module docs)."""
    _check(cfg)
    check_dataset(cfg)
    rb = cfg.robustness
    conds = conditions(OmegaConf.to_container(cfg.degrade.corruptions), list(cfg.degrade.severities))
    encodings = list(rb.encodings)
    chosen = settings(rb.methods, encodings, rb.lambdas)
    stride = records_stride(parse_settings(cfg), rb.split) * int(rb.frame_stride)
    seeds = [int(s) for s in cfg.seeds]
    say(
        f"[robustness] {len(conds)} conditions ({sum(c.clean for c in conds)} corruptions, severities 0-4) x "
        f"{len(seeds)} seeds x {len(chosen)} settings; {rb.split} split, frame stride {stride}"
    )
    gate_encodings = encodings if "gated" in rb.methods else []
    inputs = {seed: trained_inputs(cfg, seed, gate_encodings) for seed in seeds}
    streams = [
        s for seed in seeds for c in conds for s in condition_streams(c, seed, cfg.modalities, rb.split)
    ]
    streams += [s for seed in seeds for s in _extra_streams(cfg, seed)]
    artifacts = corrupted_records(cfg, streams, inputs)
    rows, views, conflicts, keep = [], [], {}, {}
    line = ProgressLine("robustness", "evaluate", len(seeds), "seeds", min_seconds=20.0)
    line.start()
    for done, seed in enumerate(seeds, start=1):
        seed_rows, seed_conflicts, view_rows = _evaluate_seed(
            cfg, inputs[seed], conds, artifacts, chosen, stride, keep
        )
        rows += seed_rows
        views += view_rows
        for key, c in seed_conflicts.items():
            conflicts[key] = np.concatenate([conflicts.get(key, np.empty(0)), c])
        line.update(done)
    line.finish(len(seeds))
    seed_rows = pd.DataFrame(rows)
    tidy = robustness_tidy(seed_rows)
    paired = paired_tidy(seed_rows)
    frames = len(next(iter(keep.values()))[0].frame)
    view = rb.extra_view
    about = {
        "data": f"{dataset_kind(cfg)} ({cfg.data.root})",
        "seeds": ", ".join(map(str, seeds)),
        "frames": f"{rb.split} split, frame stride {stride} ({frames} paired frames per condition and seed)",
        "θ_cls": "calibrated per seed and setting on the clean val split, applied unchanged under every "
        "corruption",
        "extra view": f"the {view.modality} detector on {view.corruption} severity {view.severity} "
        f"({view.name})",
    }
    out = Path(rb.out)
    table_keys, drawn = _write_report(out, tidy, paired, pd.DataFrame(views), conflicts, keep, about)
    params = {
        "robustness": OmegaConf.to_container(cfg.robustness, resolve=True),
        "degrade": OmegaConf.to_container(cfg.degrade, resolve=True),
    }
    run_id = log_report_run(cfg, "robustness", out, params)
    say(f"[robustness] report      {out}")
    return RobustnessResult(out, table_keys, drawn, run_id)
