"""The robustness study's paired comparisons on test Acc (:mod:`uavfuse.evaluation.statistics`):
``tables/differences.csv`` and the per-sequence numbers they resample.

Each family is adjusted on its own:

- ``dbf vs abf``: DBF and DBF-doc against ABF per condition, encoding and λ (the clean frames, severity 0,
  counted once as condition ``clean``);
- ``fused vs better single``: ABF (λ = 1) against the better single stream per condition and encoding, both
  on the common ground truth (``common_acc``: either modality's labels, one set of frames and labels for
  both arms), the stream chosen once per encoding on the clean val split (the higher mean common-truth Acc
  over seeds; IR on a tie);
- ``condition θ vs clean θ``: every method at λ = 1 per condition and encoding, Acc at θ_cls calibrated
  on the val split under that condition against Acc at the clean-val θ_cls, on the same test frames (the
  clean condition's row measures only the smaller calibration set: the val frames at the study's val
  frame stride against every val frame);
- ``sanity``: each stream under its own modality's reference corruption (infrared crossover, visible low
  light) at severity 4 against the clean frames.

Arms are ``method/λ/encoding`` as in the main report; every arm of a contrast is scored on the same test
sequences and seeds. Rows carry the condition (``corruption, modality, severity``) beside the main
report's columns.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from uavfuse.evaluation.statistics import FAMILY_COLUMNS, Family, StatsConfig, compare, sequence_mean

CONDITION = ["corruption", "modality", "severity"]
SETTING = ["method", "encoding", "lambda"]
SEQUENCE_COLUMNS = [*CONDITION, "split", *SETTING, "seed", "sequence", "metric", "value"]
COLUMNS = [
    "family",
    "comparison",
    *CONDITION,
    "split",
    "metric",
    "arm_a",
    "arm_b",
    *FAMILY_COLUMNS,
]
BASELINE = "abf"
CHALLENGERS = ("dbf", "dbf_doc")
SANITY = {"infrared": ("crossover", "ir"), "visible": ("low_light", "rgb")}
FUSED_LAMBDA = 1.0
FAMILIES = ("dbf vs abf", "fused vs better single", "condition θ vs clean θ", "sanity")
CONDITION_THETA = "acc_condition_theta"


def label(method: str, lam: float, encoding: str) -> str:
    return f"{method}/{float(lam)!r}/{encoding}"


class _Arms:
    """Per-sequence ``metric`` matrices [seeds × sequences] per (condition, setting), one sequence order."""

    def __init__(self, per_sequence: pd.DataFrame, metric: str = "acc") -> None:
        acc = per_sequence[per_sequence.metric == metric]
        self.seeds = tuple(sorted(int(s) for s in acc.seed.unique()))
        self.sequences = sorted(acc.sequence.astype(str).unique())
        wide = acc.pivot_table(
            index=[*CONDITION, *SETTING, "seed"], columns="sequence", values="value", dropna=False
        ).reindex(columns=self.sequences)
        self._cells = {}
        for key, block in wide.groupby(level=list(range(len(CONDITION) + len(SETTING))), sort=False):
            seeds = block.index.get_level_values("seed").astype(int)
            matrix = np.full((len(self.seeds), len(self.sequences)), np.nan)
            matrix[[self.seeds.index(s) for s in seeds]] = block.to_numpy(float)
            self._cells[key] = sequence_mean(self.seeds, matrix)

    def get(self, condition: tuple, setting: tuple):
        """The arm of ``setting`` (method, λ, encoding) under ``condition``, None when not evaluated."""
        method, lam, encoding = setting
        return self._cells.get((*condition, method, encoding, float(lam)))


def _conditions(per_sequence: pd.DataFrame) -> list[tuple]:
    """Every condition once, the clean frames as the first corruption's severity 0."""
    found = per_sequence[CONDITION].drop_duplicates().itertuples(index=False, name=None)
    out, clean = [], None
    for condition in found:
        if condition[2] == 0:
            if clean is not None:
                continue
            clean = condition
        out.append(tuple(condition))
    return out


def better_single(choice: pd.DataFrame, encoding: str) -> str | None:
    """The single stream with the higher mean clean-val Acc under ``encoding`` (``choice``: seed, method,
    encoding, value rows); IR on a tie; None if neither was evaluated."""
    means = choice[choice.encoding == encoding].groupby("method")["value"].mean().dropna()
    if means.empty:
        return None
    return max(sorted(means.index), key=lambda m: (means[m], m == "ir"))


def _rows(planned: Sequence[tuple], contrasts, config: StatsConfig) -> tuple[pd.DataFrame, Family]:
    family = compare(contrasts, config)
    head = pd.DataFrame(
        [
            {
                "family": name,
                "comparison": comparison,
                "corruption": "clean" if cond[2] == 0 else cond[0],
                "modality": "—" if cond[2] == 0 else cond[1],
                "severity": int(cond[2]),
                "split": "test",
                "metric": metric,
                "arm_a": a,
                "arm_b": b,
            }
            for name, comparison, cond, a, b, metric in planned
        ],
        columns=COLUMNS[: COLUMNS.index("mean")],
    )
    return pd.concat([head, family.table], axis=1)[COLUMNS], family


def differences(
    per_sequence: pd.DataFrame, choice: pd.DataFrame, encodings: Sequence[str], lambdas, config: StatsConfig
) -> tuple[pd.DataFrame, dict[str, Family]]:
    """Every family's rows (module docs) and each family's facts (its m and p source), by family name."""
    arms, common = _Arms(per_sequence), _Arms(per_sequence, "common_acc")
    tuned = _Arms(per_sequence, CONDITION_THETA)
    methods = list(dict.fromkeys(per_sequence.method))
    conds = _conditions(per_sequence)
    plans: dict[str, tuple[list, list]] = {name: ([], []) for name in FAMILIES}

    def add(
        family,
        comparison,
        cond,
        a_key,
        b_key,
        b_cond=None,
        source=arms,
        metric="acc",
        a_source=None,
        tags=("", ""),
    ) -> None:
        a, b = (a_source or source).get(cond, a_key), source.get(b_cond or cond, b_key)
        if a is not None and b is not None:
            names = (label(*a_key) + tags[0], label(*b_key) + tags[1])
            plans[family][0].append((family, comparison, cond, *names, metric))
            plans[family][1].append([(1.0, a), (-1.0, b)])

    for cond in conds:
        for encoding in encodings:
            for lam in lambdas:
                for method in CHALLENGERS:
                    add(
                        "dbf vs abf",
                        f"{method} − abf",
                        cond,
                        (method, lam, encoding),
                        (BASELINE, 1.0, encoding),
                    )
            single = better_single(choice, encoding)
            if single is not None:
                add(
                    "fused vs better single",
                    f"abf − {single} (chosen on clean val)",
                    cond,
                    (BASELINE, FUSED_LAMBDA, encoding),
                    (single, 1.0, encoding),
                    source=common,
                    metric="common_acc",
                )
            for method in methods:
                add(
                    "condition θ vs clean θ",
                    f"{method}: θ from condition val − θ from clean val",
                    cond,
                    (method, 1.0, encoding),
                    (method, 1.0, encoding),
                    a_source=tuned,
                    tags=(" @ condition-val θ", " @ clean-val θ"),
                )
    clean = next((c for c in conds if c[2] == 0), None)
    for modality, (corruption, method) in SANITY.items():
        hit = [c for c in conds if c[0] == corruption and c[1] == modality and c[2] == 4]
        if hit and clean is not None:
            for encoding in encodings[:1]:
                key = (method, 1.0, encoding)
                add("sanity", f"{method}: severity 4 − clean", hit[0], key, key, clean)
    frames, families = [], {}
    for name, (planned, contrasts) in plans.items():
        if planned:
            rows, families[name] = _rows(planned, contrasts, config)
            frames.append(rows)
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
    return table, families


def sequence_frame(parts: Sequence[pd.DataFrame]) -> pd.DataFrame:
    """The tidy per-sequence rows (:data:`SEQUENCE_COLUMNS`; metrics ``acc``, ``common_acc`` and, where
    evaluated, ``acc_condition_theta``) from the evaluation's per-sequence frames."""
    if not parts:
        return pd.DataFrame(columns=SEQUENCE_COLUMNS)
    wide = pd.concat(parts, ignore_index=True)
    keys = [c for c in SEQUENCE_COLUMNS if c not in ("metric", "value")]
    metrics = [m for m in ("acc", "common_acc", CONDITION_THETA) if m in wide.columns]
    tidy = wide.melt(id_vars=keys, value_vars=metrics, var_name="metric", value_name="value")
    tidy["lambda"] = tidy["lambda"].astype(float)
    return tidy[SEQUENCE_COLUMNS]
