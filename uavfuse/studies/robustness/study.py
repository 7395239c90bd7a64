"""The robustness study (``task: robustness``, ``make run EXP=robustness``): the main job's detectors under
controlled degradation, every method evaluated per condition, a report in ``robustness.out``.

Steps: the conditions of ``degrade`` (:mod:`uavfuse.studies.robustness.conditions`); per seed the main job's
artifacts, read-only (:mod:`uavfuse.studies.robustness.records`); the corrupted streams' records (the
scored split at every ``frame_stride``-th record frame, val at every ``val_frame_stride``-th), built in
``robustness.workers`` processes; θ_cls per setting calibrated on the clean val split and, per condition,
on the val split under that condition; every setting's metrics per (seed, condition) on the
``robustness.split`` frames (:mod:`uavfuse.studies.robustness.evaluate`); the N-view section
(``robustness.extra_view``); tables, figures and ``findings.md`` written into a temporary folder that
replaces ``out`` only when complete; an MLflow run (``kind=robustness``) under the study's parent run
holding the report.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from uavfuse.errors import ConfigError
from uavfuse.evaluation.scoring import acc_per_sequence, calibrated_thetas, method_output, score_candidates
from uavfuse.evaluation.statistics import stats_config
from uavfuse.evidential import ENCODINGS
from uavfuse.fusion.methods import FUSION_ORDER, METHODS, Method, stream_conflict
from uavfuse.names import EVAL_SPLITS, STREAM_METHODS
from uavfuse.records.paired import PairedFrames
from uavfuse.report.render import write_table
from uavfuse.studies.base import FolderStudy
from uavfuse.studies.robustness import figures
from uavfuse.studies.robustness.conditions import Condition, conditions, parse_corruption
from uavfuse.studies.robustness.differences import differences, sequence_frame
from uavfuse.studies.robustness.evaluate import (
    both_detect,
    condition_rows,
    decision_correct,
    settings,
)
from uavfuse.studies.robustness.findings import findings
from uavfuse.studies.robustness.records import (
    CorruptedStream,
    SeedInputs,
    condition_streams,
    corrupted_records,
    paired_views,
    trained_inputs,
)
from uavfuse.studies.robustness.tables import (
    paired_table,
    paired_tidy,
    robustness_table,
    robustness_tidy,
    views_table,
)
from uavfuse.workflow.artifacts import Artifact
from uavfuse.workflow.datasets import dataset_kind
from uavfuse.workflow.inference import records_stride
from uavfuse.workflow.networks import load_gate
from uavfuse.workflow.settings import parse_settings

FIGURE_LAMBDA = 1.0  # DBF methods' λ in the figures and the N-view section: the λ the others run at
UNCERTAINTY_METHODS = ("abf", "dbf", "dbf_doc")


def _subsample(rb: DictConfig, split: str) -> int:
    """Every how many record frames of ``split`` the study reads (val: calibration; the scored split)."""
    return int(rb.val_frame_stride if split == "val" else rb.frame_stride)


def _extra_streams(cfg: DictConfig, seed: int) -> list[CorruptedStream]:
    view = cfg.robustness.extra_view
    scope, name = parse_corruption(view.corruption, "robustness.extra_view.corruption")
    degradation = Condition(scope, name, int(view.severity)).degradation(seed)
    if not degradation.touches(view.modality):
        raise ConfigError(
            f"robustness.extra_view: {view.corruption} does not change the {view.modality} frames"
        )
    return [
        CorruptedStream(seed, view.modality, split, degradation, view.name, _subsample(cfg.robustness, split))
        for split in EVAL_SPLITS
    ]


def _tag(rows: list[dict], **head) -> list[dict]:
    return [{**head, **row} for row in rows]


def _clean_val_acc(val, thetas, gates, variant, seed: int) -> list[dict]:
    """Clean val Acc of the single streams at their θ on the common ground truth (``seed, method,
    encoding, value``): the choice of the better single stream."""
    rows = []
    for setting, theta in thetas.items():
        if setting.name in STREAM_METHODS:
            out = method_output(val, setting, gates)
            acc = acc_per_sequence(out, score_candidates(out, val, FUSION_ORDER), val, theta, variant)
            rows.append(
                {"seed": seed, "method": setting.name, "encoding": setting.encoding, "value": np.nanmean(acc)}
            )
    return rows


def _evaluate_seed(cfg, inputs: SeedInputs, conds, artifacts, chosen, strides, keep):
    """Seed-level metric rows of every condition, their per-sequence Acc, the clean val Acc of the single
    streams, the C samples (vacuous) and the N-view rows; ``strides[split]``: the record frame stride read."""
    rb = cfg.robustness
    gates = {e: load_gate(a) for e, a in inputs.gates.items()}
    variant = cfg.eval.acc_variant
    val = paired_views(inputs.clean["val"], {}, 1)
    thetas = calibrated_thetas(val, chosen, gates, variant)
    choice = _clean_val_acc(val, thetas, gates, variant, inputs.seed)
    clean = inputs.clean[rb.split]
    rows, sequences, conflicts = [], [], {}

    def views(condition: Condition, split: str) -> PairedFrames:
        streams = condition_streams(condition, inputs.seed, cfg.modalities, split, _subsample(rb, split))
        return paired_views(inputs.clean[split], {s.view: artifacts[s] for s in streams}, strides[split])

    for condition in conds:
        paired = views(condition, rb.split)
        condition_thetas = calibrated_thetas(views(condition, "val"), chosen, gates, variant)
        head = {
            "seed": inputs.seed,
            "corruption": condition.name,
            "modality": condition.scope,
            "severity": condition.severity,
            "split": rb.split,
        }
        c = {encoding: stream_conflict(paired, encoding) for encoding in rb.encodings}
        metric_rows, per_sequence = condition_rows(paired, thetas, gates, variant, c, condition_thetas)
        rows += _tag(metric_rows, **head)
        sequences.append(per_sequence.assign(**head))
        both = both_detect(paired)
        for encoding, values in c.items():
            conflicts[(encoding, condition.scope, condition.name, condition.severity)] = values[both]
        keep[(inputs.seed, condition)] = (paired, thetas)
    extra = {s.split: s for s in _extra_streams(cfg, inputs.seed)}
    chosen_views = [Method(m, FIGURE_LAMBDA, e) for m in rb.view_methods for e in rb.encodings]
    view_rows = []
    for label, added in (("2 streams", ()), (f"3 views (+{rb.extra_view.name})", tuple(extra.values()))):
        by_split = {s.split: {s.view: artifacts[s]} for s in added}
        val = paired_views(inputs.clean["val"], by_split.get("val", {}), strides["val"])
        test = paired_views(clean, by_split.get(rb.split, {}), strides[rb.split])
        view_thetas = calibrated_thetas(val, chosen_views, gates, variant)
        c = {encoding: stream_conflict(test, encoding) for encoding in rb.encodings}
        view_rows += _tag(
            condition_rows(test, view_thetas, gates, variant, c)[0], seed=inputs.seed, views=label
        )
    return rows, sequences, choice, conflicts, view_rows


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
            setting = Method(method, FIGURE_LAMBDA, top.encoding)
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


@dataclass(frozen=True)
class Built:
    """What the evaluation reads: the conditions, the settings evaluated, each seed's trained inputs,
    every corrupted stream's records artifact and the frame stride read per split (``val``: calibration)."""

    conditions: list[Condition]
    settings: list[Method]
    inputs: dict[int, SeedInputs]
    artifacts: dict[CorruptedStream, Artifact]
    strides: dict[str, int]


@dataclass(frozen=True)
class Evaluated:
    """The per-seed metric rows as tidy tables, the per-sequence Acc and the paired comparisons with their
    families, the N-view rows, the C samples per (encoding, scope, corruption, severity), each (seed,
    condition)'s paired frames and θs, and the report's ``about``."""

    tidy: pd.DataFrame
    paired: pd.DataFrame
    per_sequence: pd.DataFrame
    differences: pd.DataFrame
    families: dict
    views: pd.DataFrame
    conflicts: dict[tuple, np.ndarray]
    keep: dict[tuple, tuple]
    about: dict[str, str]


class RobustnessStudy(FolderStudy):
    """The robustness study (module docs)."""

    name = "robustness"
    title = "robustness"

    def check(self) -> None:
        """The config, the dataset and every seed's trained main job (opened read-only)."""
        super().check()
        cfg, rb = self.cfg, self.cfg.robustness
        if rb.split not in EVAL_SPLITS:
            raise ConfigError(f"robustness.split must be val or test, got {rb.split!r}")
        for key in ("frame_stride", "val_frame_stride"):
            if isinstance(rb[key], bool) or int(rb[key]) < 1:
                raise ConfigError(f"robustness.{key} must be an int >= 1, got {rb[key]!r}")
        unknown = sorted(set(rb.methods) - set(METHODS)) + sorted(set(rb.encodings) - set(ENCODINGS))
        if unknown or not rb.methods or not rb.encodings:
            raise ConfigError(f"robustness: unknown or no methods/encodings {unknown}; methods {METHODS}")
        if "abf" not in rb.methods:
            raise ConfigError("robustness.methods must include abf: the paired comparison is against it")
        if rb.extra_view.modality not in cfg.modalities:
            raise ConfigError(
                f"robustness.extra_view.modality: {rb.extra_view.modality!r} is not a study modality"
            )
        gate_encodings = list(rb.encodings) if "gated" in rb.methods else []
        self.inputs = {int(seed): trained_inputs(cfg, int(seed), gate_encodings) for seed in cfg.seeds}

    def build(self) -> Built:
        cfg, rb = self.cfg, self.cfg.robustness
        conds = conditions(OmegaConf.to_container(cfg.degrade.corruptions), list(cfg.degrade.severities))
        encodings = list(rb.encodings)
        chosen = settings(rb.methods, encodings, rb.lambdas)
        parsed = parse_settings(cfg)
        splits = list(dict.fromkeys(["val", rb.split]))
        strides = {split: records_stride(parsed, split) * _subsample(rb, split) for split in splits}
        seeds = [int(s) for s in cfg.seeds]
        self.say(
            "plan",
            f"{len(conds)} conditions ({sum(c.clean for c in conds)} corruptions, severities 0-4) x "
            f"{len(seeds)} seeds x {len(chosen)} settings; {rb.split} split, frame stride "
            f"{strides[rb.split]}; condition θ on val, frame stride {strides['val']}",
        )
        inputs = self.inputs
        streams = [
            s
            for seed in seeds
            for c in conds
            for split in splits
            for s in condition_streams(c, seed, cfg.modalities, split, _subsample(rb, split))
        ]
        streams += [s for seed in seeds for s in _extra_streams(cfg, seed)]
        workers = int(rb.workers)
        artifacts = corrupted_records(
            cfg, streams, inputs, lambda fn, tasks: self.in_workers("records", fn, tasks, workers, "passes")
        )
        return Built(conds, chosen, inputs, artifacts, strides)

    def evaluate(self, built: Built) -> Evaluated:
        cfg, rb = self.cfg, self.cfg.robustness
        seeds = list(built.inputs)
        rows, sequences, choice, views, conflicts, keep = [], [], [], [], {}, {}
        for seed in self.progress("evaluate", seeds, "seeds"):
            seed_rows, seed_sequences, seed_choice, seed_conflicts, view_rows = _evaluate_seed(
                cfg,
                built.inputs[seed],
                built.conditions,
                built.artifacts,
                built.settings,
                built.strides,
                keep,
            )
            rows += seed_rows
            sequences += seed_sequences
            choice += seed_choice
            views += view_rows
            for key, c in seed_conflicts.items():
                conflicts[key] = np.concatenate([conflicts.get(key, np.empty(0)), c])
        seed_rows = pd.DataFrame(rows)
        frames = len(next(iter(keep.values()))[0].frame)
        val_frames = len(paired_views(built.inputs[seeds[0]].clean["val"], {}, built.strides["val"]).frame)
        view = rb.extra_view
        about = {
            "data": f"{dataset_kind(cfg)} ({cfg.data.root})",
            "seeds": ", ".join(map(str, seeds)),
            "frames": f"{rb.split} split, frame stride {built.strides[rb.split]} ({frames} paired frames per "
            "condition and seed)",
            "θ_cls": "calibrated per seed and setting on the clean val split (every frame), applied "
            "unchanged under every corruption; second arm (condition θ): calibrated on the val split under "
            f"the same condition, frame stride {built.strides['val']} ({val_frames} paired frames per "
            "condition and seed; the N-view section calibrates on these frames too)",
            "extra view": f"the {view.modality} detector on {view.corruption} severity {view.severity} "
            f"({view.name})",
        }
        per_sequence = sequence_frame(sequences)
        with self.phase("statistics"):
            table, families = differences(
                per_sequence,
                pd.DataFrame(choice),
                list(rb.encodings),
                list(rb.lambdas),
                stats_config(cfg.stats),
            )
        return Evaluated(
            robustness_tidy(seed_rows),
            paired_tidy(seed_rows),
            per_sequence,
            table,
            families,
            pd.DataFrame(views),
            conflicts,
            keep,
            about,
        )

    def write(self, evaluated: Evaluated, folder: Path) -> None:
        ev = evaluated
        tables = [
            robustness_table(ev.tidy, (f"Frames: {ev.about['frames']}.",)),
            paired_table(ev.paired),
            views_table(ev.views),
        ]
        for table in tables:
            write_table(table, folder / "tables")
        ev.differences.to_csv(folder / "tables" / "differences.csv", index=False)
        ev.per_sequence.to_csv(folder / "per_sequence.csv", index=False)
        figure_dir = folder / "figures"
        for encoding in dict.fromkeys(ev.tidy.encoding):
            path = figure_dir / f"acc_severity_{encoding}.png"
            figures.acc_figure(ev.tidy, encoding, FIGURE_LAMBDA, path)
        for encoding in dict.fromkeys(key[0] for key in ev.conflicts):
            of_encoding = {key[1:]: c for key, c in ev.conflicts.items() if key[0] == encoding}
            path = figure_dir / f"conflict_distribution_{encoding}.png"
            figures.conflict_figure(of_encoding, encoding, path)
        title, u_samples = _uncertainty_samples(ev.keep, ev.tidy)
        figures.uncertainty_figure(u_samples, title, figure_dir / "u_fused_right_wrong.png")
        stats = stats_config(self.cfg.stats)
        views = views_table(ev.views).tidy
        text = findings(ev.tidy, ev.paired, ev.differences, ev.families, stats, views, ev.about)
        (folder / "findings.md").write_text(text, encoding="utf-8")

    def params(self) -> dict:
        return super().params() | {"degrade": OmegaConf.to_container(self.cfg.degrade, resolve=True)}
