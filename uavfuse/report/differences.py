"""The main report's paired comparisons: ``tables/differences.{csv,md,tex}`` and ``per_sequence.csv``.

An *arm* is a method with its λ and encoding (``dbf/1.0/vacuous``), scored under its own rule as in
Table 1 (single streams on their own modality's labels, fused methods on either modality's). Rows, on
the test split for ``acc``, ``ap50`` and ``miou``:

- every fused method of the selection against the better single stream, that stream chosen per metric
  on val (the higher mean over seeds; IR on a tie); once as Table 1 scores them, and once with every
  method on the common ground truth (``common_acc``, ``common_ap50``, ``common_miou``: either modality's
  labels for single streams too, so both arms are read on one set of frames and labels);
- each other logged λ of DBF and DBF-doc against λ = 1, at the selection's encoding;
- each method under another logged encoding against the vacuous one, at its selected λ.

``mean`` = a − b; the interval, p, q and verdict come from :mod:`uavfuse.evaluation.statistics`. Two
families, each with its own correction (column ``family``): ``headline``, the study's claim stated before
the data are read (fusion better than either stream) — :data:`HEADLINE_METHOD` (DBF) against the better
single stream on ``acc``, ``ap50`` and ``miou`` under both rules, and against the other single stream
(``fused vs other single``) the same way (m = 12) — and ``main``, every other row (the other fused methods,
λ and encodings: exploratory). ``per_sequence.csv`` (tidy: ``split, method, lambda, encoding, seed, sequence,
metric, value``; metrics ``acc``, ``miou`` and ``present_frames``, so a split's Acc is the mean of ``acc``
over sequences and its mIoU Σ miou·present_frames / Σ present_frames) lets any tool recompute the
intervals of Acc and mIoU.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from uavfuse.evaluation.statistics import (
    FAMILY_COLUMNS,
    Arm,
    Family,
    PooledAP,
    SeedFrames,
    SequenceRatio,
    StatsConfig,
    compare,
    describe,
    scheme,
    sequence_mean,
)
from uavfuse.names import EVAL_SPLITS, STREAM_METHODS

from .collect import StudyRuns, canonical, fetch_csvs
from .layout import DISPLAY, Block, Column, Table, Text, ordered_methods, unavailable

METRICS = ("acc", "ap50", "miou")
COMMON = tuple(f"common_{m}" for m in METRICS)  # the same metrics with every method on either modality's GT
SPLIT = "test"
CHOICE_SPLIT = "val"
HEADLINE_METHOD = "dbf"
FAMILIES = ("headline", "main")
FAMILY_TITLES = {
    "headline": "the study's claim, DBF against each single stream on every metric and rule",
    "main": "every other comparison (other fused methods, λ, encodings)",
}
PER_SEQUENCE_COLUMNS = ["split", "method", "lambda", "encoding", "seed", "sequence", "metric", "value"]
DIFFERENCE_COLUMNS = [
    "family",
    "comparison",
    "split",
    "metric",
    "arm_a",
    "arm_b",
    *FAMILY_COLUMNS,
]
SEQUENCE_COLUMNS = ("sequence", "acc", "iou_sum", "present")  # and their common_ twins where logged
CANDIDATE_COLUMNS = ("sequence", "score", "hit")
RESAMPLING_NOTE = (
    "Acc is resampled as a mean of per-sequence values, mIoU as a ratio of per-sequence sums (IoU over "
    "present frames); AP@0.5 does not decompose by sequence and is recomputed on each replicate's frames "
    "(every frame weighted by its sequence's draw count)."
)


@dataclass(frozen=True)
class ArmKey:
    """A method with its λ and encoding, as the runs' tags spell them."""

    method: str
    lam: str
    encoding: str

    @property
    def label(self) -> str:
        return f"{self.method}/{self.lam}/{self.encoding}"


def _arm_runs(study: StudyRuns, theta_cls: str) -> dict[ArmKey, dict[int, str]]:
    counted = study.evals[study.evals["counted"] & (study.evals["theta_cls"] == theta_cls)]
    arms: dict[ArmKey, dict[int, str]] = {}
    columns = ("run_id", "fusion", "lambda", "encoding", "seed")
    for run_id, method, lam, encoding, seed in zip(*(counted[c] for c in columns), strict=True):
        arms.setdefault(ArmKey(method, lam, encoding), {})[int(seed)] = run_id
    return arms


def _tables(study: StudyRuns, arms, path: str, required) -> dict[str, pd.DataFrame]:
    ids = {run for runs in arms.values() for run in runs.values()}
    runs = study.evals[study.evals["run_id"].isin(ids)]
    return fetch_csvs(study, runs, path, required=required)


def per_sequence_frame(sequence_tables: Mapping[str, pd.DataFrame], arms, split: str) -> pd.DataFrame:
    """The tidy ``per_sequence.csv`` rows of one split (module docs)."""
    parts = []
    for key, runs in arms.items():
        for seed, run_id in runs.items():
            table = sequence_tables.get(run_id)
            if table is None:
                continue
            with np.errstate(invalid="ignore", divide="ignore"):
                miou = np.where(table["present"] > 0, table["iou_sum"] / table["present"], np.nan)
            values = {"acc": table["acc"], "miou": miou, "present_frames": table["present"]}
            for metric, value in values.items():
                parts.append(
                    pd.DataFrame(
                        {
                            "split": split,
                            "method": key.method,
                            "lambda": key.lam,
                            "encoding": key.encoding,
                            "seed": seed,
                            "sequence": table["sequence"].astype(str),
                            "metric": metric,
                            "value": np.asarray(value, dtype=float),
                        }
                    )
                )
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=PER_SEQUENCE_COLUMNS)


class _ArmBuilder:
    """Arms of :mod:`uavfuse.evaluation.statistics` from the runs' per-sequence and candidate tables,
    aligned on one sequence order, built once per (arm, metric, seeds)."""

    def __init__(self, arms, sequence_tables, candidate_tables) -> None:
        self.arms, self.sequence_tables, self.candidate_tables = arms, sequence_tables, candidate_tables
        names = {str(s) for t in sequence_tables.values() for s in t["sequence"]}
        self.sequences = sorted(names)
        self.index = {name: i for i, name in enumerate(self.sequences)}
        self._built: dict[tuple, Arm] = {}

    def _matrix(self, key: ArmKey, seeds, column: str) -> np.ndarray:
        out = np.full((len(seeds), len(self.sequences)), np.nan)
        for row, seed in enumerate(seeds):
            table = self.sequence_tables[self.arms[key][seed]]
            out[row, table["sequence"].astype(str).map(self.index).to_numpy()] = table[column].to_numpy(float)
        return out

    def _frames(self, key: ArmKey, seed: int, present_column: str) -> SeedFrames:
        table = self.candidate_tables[self.arms[key][seed]]
        present = self._matrix(key, (seed,), present_column)[0]
        return SeedFrames(
            table["sequence"].astype(str).map(self.index).to_numpy(int),
            table["score"].to_numpy(float),
            table["hit"].astype(bool).to_numpy(),
            np.nan_to_num(present),
        )

    def has(self, key: ArmKey, seed: int, metric: str) -> bool:
        run = self.arms.get(key, {}).get(seed)
        if run is None or run not in self.sequence_tables:
            return False
        if metric.startswith("common_") and "common_acc" not in self.sequence_tables[run]:
            return False
        return run in self.candidate_tables or not metric.endswith("ap50")

    def arm(self, key: ArmKey, metric: str, seeds: tuple[int, ...]) -> Arm:
        """``metric`` (:data:`METRICS`, or its ``common_`` twin on the common ground truth) of ``key``."""
        cache = (key, metric, seeds)
        if cache not in self._built:
            prefix = "common_" if metric.startswith("common_") else ""
            name = metric.removeprefix(prefix)
            if name == "acc":
                arm = sequence_mean(seeds, self._matrix(key, seeds, f"{prefix}acc"))
            elif name == "miou":
                present = self._matrix(key, seeds, f"{prefix}present")
                arm = SequenceRatio(seeds, self._matrix(key, seeds, f"{prefix}iou_sum"), present)
            else:  # a fused method's own ground truth is the common one: one arm for both
                present = self._matrix(key, seeds, f"{prefix}present")
                same = (key, "ap50", seeds, present.tobytes())
                arm = self._built.get(same) or PooledAP(
                    seeds, tuple(self._frames(key, s, f"{prefix}present") for s in seeds)
                )
                self._built[same] = arm
            self._built[cache] = arm
        return self._built[cache]


def better_single(metrics: pd.DataFrame, encoding: str, lam: str, metric: str) -> str | None:
    """The single stream with the higher mean ``metric`` on val over seeds (IR on a tie), None if neither."""
    rows = metrics[
        (metrics.split == CHOICE_SPLIT)
        & (metrics.metric == metric)
        & metrics.fusion.isin(list(STREAM_METHODS))
        & (metrics.encoding == encoding)
        & (metrics["lambda"] == lam)
    ]
    means = rows.groupby("fusion")["value"].mean().dropna()
    if means.empty:
        return None
    return max(ordered_methods(list(means.index)), key=lambda m: (means[m], m == "ir"))


def _planned(study: StudyRuns, selection, arms) -> list[tuple[str, str, ArmKey, ArmKey]]:
    """(comparison label, metric, a, b) of every row (module docs), in table order."""
    enc, theta = selection.encoding, selection.theta_cls
    one = canonical("lambda", 1.0)
    metrics = study.metrics[study.metrics["theta_cls"] == theta]
    rows, against_other = [], []
    fused = [m for m in ordered_methods(list(selection.lambdas)) if m not in STREAM_METHODS]
    for truth, names in (("", METRICS), (", common GT", COMMON)):
        for metric in names:
            lam = selection.lambdas.get("ir", selection.lambdas.get("rgb", one))
            single = better_single(metrics, enc, lam, metric)
            if single is None:
                continue
            b = ArmKey(single, selection.lambdas[single], enc)
            rows += [
                (f"fused vs better single{truth}", metric, ArmKey(m, selection.lambdas[m], enc), b)
                for m in fused
            ]
            other = [s for s in STREAM_METHODS if s != single and s in selection.lambdas]
            if HEADLINE_METHOD in fused and other:
                a = ArmKey(HEADLINE_METHOD, selection.lambdas[HEADLINE_METHOD], enc)
                against_other.append(
                    (
                        f"fused vs other single{truth}",
                        metric,
                        a,
                        ArmKey(other[0], selection.lambdas[other[0]], enc),
                    )
                )
    rows += against_other
    lams = sorted({k.lam for k in arms if k.encoding == enc}, key=float)
    for metric in METRICS:
        for method in ordered_methods(list({k.method for k in arms})):
            base = ArmKey(method, one, enc)
            rows += [
                ("λ vs 1", metric, ArmKey(method, lam, enc), base)
                for lam in lams
                if lam != one and ArmKey(method, lam, enc) in arms and base in arms
            ]
    default = canonical("encoding", "vacuous")
    for metric in METRICS:
        for method in ordered_methods(list(selection.lambdas)):
            lam = selection.lambdas[method]
            base = ArmKey(method, lam, default)
            others = sorted({k.encoding for k in arms if k.method == method and k.lam == lam} - {default})
            rows += [
                ("encoding vs vacuous", metric, ArmKey(method, lam, e), base) for e in others if base in arms
            ]
    return rows


def family_of(comparison: str, a: ArmKey) -> str:
    """The family of a row (module docs): ``headline`` or ``main``."""
    headline = comparison.startswith("fused vs") and a.method == HEADLINE_METHOD
    return FAMILIES[0] if headline else FAMILIES[1]


@dataclass(frozen=True)
class Differences:
    """The differences table, the per-sequence rows and each family's facts (name → Family; none when
    nothing could be compared)."""

    table: Table
    rows: pd.DataFrame
    per_sequence: pd.DataFrame
    families: dict[str, Family]


def _name(key: ArmKey) -> str:
    return DISPLAY.get(key.method, key.method)


def differences(study: StudyRuns, selection, config: StatsConfig) -> Differences:
    """The report's paired comparisons of ``selection`` (module docs)."""
    arms = _arm_runs(study, selection.theta_cls)
    sequence_tables = {
        split: _tables(study, arms, f"tables/per_sequence_{split}.csv", SEQUENCE_COLUMNS)
        for split in EVAL_SPLITS
    }
    per_sequence = pd.concat(
        [per_sequence_frame(sequence_tables[s], arms, s) for s in EVAL_SPLITS], ignore_index=True
    )
    title = "Paired differences a − b with intervals and corrected verdicts"
    if not sequence_tables[SPLIT]:
        empty = pd.DataFrame(columns=DIFFERENCE_COLUMNS)
        note = "no eval run has per-sequence numbers (tables/per_sequence_test.csv): rerun the evaluations"
        return Differences(unavailable("differences", title, note), empty, per_sequence, {})
    candidates = _tables(study, arms, f"tables/candidates_{SPLIT}.csv", CANDIDATE_COLUMNS)
    builder = _ArmBuilder(arms, sequence_tables[SPLIT], candidates)
    planned, contrasts = [], []
    for comparison, metric, a, b in _planned(study, selection, arms):
        seeds = tuple(
            s
            for s in sorted(set(arms.get(a, {})) & set(arms.get(b, {})))
            if builder.has(a, s, metric) and builder.has(b, s, metric)
        )
        if not seeds:
            continue
        planned.append((family_of(comparison, a), comparison, metric, a, b))
        contrasts.append([(1.0, builder.arm(a, metric, seeds)), (-1.0, builder.arm(b, metric, seeds))])
    ordered, parts, families = [], [], {}
    for name in FAMILIES:
        rows = [(i, row) for i, row in enumerate(planned) if row[0] == name]
        if not rows:
            continue
        families[name] = compare([contrasts[i] for i, _ in rows], config)
        head = pd.DataFrame(
            [
                {
                    "family": family,
                    "comparison": comparison,
                    "split": SPLIT,
                    "metric": metric,
                    "arm_a": a.label,
                    "arm_b": b.label,
                }
                for _, (family, comparison, metric, a, b) in rows
            ]
        )
        parts.append(pd.concat([head, families[name].table], axis=1)[DIFFERENCE_COLUMNS])
        ordered += [row for _, row in rows]
    table = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=DIFFERENCE_COLUMNS)
    return Differences(_table(table, ordered, families, config), table, per_sequence, families)


def _table(rows: pd.DataFrame, planned, families: Mapping[str, Family], config: StatsConfig) -> Table:
    bodies: dict[str, list] = {name: [] for name in families}
    for (name, kind, metric, a, b), r in zip(planned, rows.to_dict("records"), strict=True):
        label = f"{_name(a)} {a.lam}/{a.encoding} − {_name(b)} {b.lam}/{b.encoding}"
        interval = f"{r['mean']:+.4f} [{r['ci_lo']:+.4f}, {r['ci_hi']:+.4f}]"
        bodies[name].append(
            (
                Text(kind),
                Text(metric),
                Text(label),
                Text(interval, rf"${r['mean']:+.4f}$ [${r['ci_lo']:+.4f}$, ${r['ci_hi']:+.4f}$]"),
                Text(f"{r['q']:.3g}"),
                Text(r["verdict"]),
            )
        )
    blocks = [Block(tuple(bodies[n]), f"{n}: {FAMILY_TITLES[n]} (m = {f.m})") for n, f in families.items()]
    schemes = " ".join(scheme(config, family, f"{name} comparisons") for name, family in families.items())
    return Table(
        key="differences",
        title="Paired differences a − b with intervals and corrected verdicts",
        caption=(
            "Test split; arms method λ/encoding, each scored under its own rule as in Table 1, or, in the "
            "rows marked common GT, every arm on the common ground truth (either modality's labels); the "
            "better single stream chosen per metric on val. Two families (blocks), each corrected on its "
            f"own: {schemes} {RESAMPLING_NOTE}"
        ),
        tidy=rows,
        columns=(
            Column("Comparison", "Comparison", "l"),
            Column("Metric", "Metric", "l"),
            Column("a − b", r"$a - b$", "l"),
            Column("mean [95 % CI]", r"mean [95\,\% CI]", "l"),
            Column("q", "$q$"),
            Column("Verdict", "Verdict", "l"),
        ),
        blocks=tuple(blocks),
    )


def summary_lines(diff: Differences) -> list[str]:
    """The headline family: DBF against the better single stream on val, then against the other one, on
    each metric (Table 1's rules, then the common ground truth), one sentence each with its interval and
    corrected verdict."""
    rows = diff.rows[diff.rows.family == FAMILIES[0]]
    name = DISPLAY.get(HEADLINE_METHOD, HEADLINE_METHOD)
    lines = []
    for r in rows.to_dict("records"):
        single = DISPLAY.get(r["arm_b"].split("/")[0], r["arm_b"])
        metric = r["metric"].removeprefix("common_")
        truth = ", common GT" if metric != r["metric"] else ""
        which = "better" if r["comparison"].startswith("fused vs better") else "other"
        lines.append(
            describe(f"{name} − {single} (the {which} single stream on val), test {metric}{truth}", r, 4)
        )
    return lines
