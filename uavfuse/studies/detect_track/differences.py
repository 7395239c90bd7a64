"""The detect-track study's contrasts on test Acc (:mod:`uavfuse.evaluation.statistics`):
``tables/differences.csv`` and the per-sequence numbers they resample.

Families (each the comparisons one findings section states, adjusted on its own):

- ``detect-track vs detect``: per data set and method, each tracking configuration − ``detect``;
- ``tracking effect``: each tracking configuration − detection under its DETECT-branch thresholds
  (``detect_gates_<peak|verify>``, tracking off), and ``gating effect``: those gates − ``detect``; the two
  add up to the first;
- ``verify vs peak`` (explanation 1): per data set and method, ``detect_track_verify − detect_track_peak``;
- ``reappearance vs default`` (explanation 2): per method and tracking configuration, its gain over
  ``detect`` on ``reappearance`` − its gain on ``default``. The two data sets hold different sequences:
  each set's sequences are drawn on their own, the seeds are shared.

An arm is ``<data>:<configuration>:<method>/1.0/vacuous`` (the study's λ and encoding).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from uavfuse.evaluation.statistics import FAMILY_COLUMNS, Family, StatsConfig, compare, sequence_mean

SEQUENCE_COLUMNS = ["data", "configuration", "method", "seed", "split", "sequence", "metric", "value"]
COLUMNS = [
    "family",
    "comparison",
    "data",
    "method",
    "configuration",
    "split",
    "metric",
    "arm_a",
    "arm_b",
    *FAMILY_COLUMNS,
]
DETECT = "detect"
TRACKING = ("detect_track_peak", "detect_track_verify")
GATES = {"detect_track_peak": "detect_gates_peak", "detect_track_verify": "detect_gates_verify"}
FAMILIES = (
    "detect-track vs detect",
    "tracking effect",
    "gating effect",
    "verify vs peak",
    "reappearance vs default",
)


def arm_label(data: str, configuration: str, method: str) -> str:
    return f"{data}:{configuration}:{method}/1.0/vacuous"


class _Arms:
    """Acc per sequence as [seeds × sequences] per (data, configuration, method), the seeds shared."""

    def __init__(self, per_sequence: pd.DataFrame) -> None:
        acc = per_sequence[(per_sequence.metric == "acc") & (per_sequence.split == "test")]
        self.seeds = tuple(sorted(int(s) for s in acc.seed.unique()))
        self._cells = {}
        for (data, configuration, method), block in acc.groupby(
            ["data", "configuration", "method"], sort=False
        ):
            wide = block.pivot_table(index="seed", columns="sequence", values="value", dropna=False)
            wide = wide.reindex(index=list(self.seeds), columns=sorted(wide.columns))
            self._cells[(data, configuration, method)] = sequence_mean(self.seeds, wide.to_numpy(float), data)

    def get(self, data: str, configuration: str, method: str):
        return self._cells.get((data, configuration, method))


def differences(
    per_sequence: pd.DataFrame, methods: Sequence[str], config: StatsConfig
) -> tuple[pd.DataFrame, dict[str, Family]]:
    """Every family's rows (module docs) and each family's facts, by family name."""
    arms = _Arms(per_sequence)
    datas = list(dict.fromkeys(per_sequence.data))
    plans: dict[str, tuple[list, list]] = {name: ([], []) for name in FAMILIES}

    def add(family, comparison, data, method, configuration, a, b, terms) -> None:
        if all(arm is not None for _, arm in terms):
            plans[family][0].append((family, comparison, data, method, configuration, a, b))
            plans[family][1].append(terms)

    for data in datas:
        for method in methods:
            detect = arms.get(data, DETECT, method)
            for configuration in TRACKING:
                add(
                    "detect-track vs detect",
                    f"{configuration} − detect",
                    data,
                    method,
                    configuration,
                    arm_label(data, configuration, method),
                    arm_label(data, DETECT, method),
                    [(1.0, arms.get(data, configuration, method)), (-1.0, detect)],
                )
                gates = GATES[configuration]
                add(
                    "tracking effect",
                    f"{configuration} − {gates}",
                    data,
                    method,
                    configuration,
                    arm_label(data, configuration, method),
                    arm_label(data, gates, method),
                    [(1.0, arms.get(data, configuration, method)), (-1.0, arms.get(data, gates, method))],
                )
                add(
                    "gating effect",
                    f"{gates} − detect",
                    data,
                    method,
                    gates,
                    arm_label(data, gates, method),
                    arm_label(data, DETECT, method),
                    [(1.0, arms.get(data, gates, method)), (-1.0, detect)],
                )
            add(
                "verify vs peak",
                "verify − peak",
                data,
                method,
                "detect_track_verify",
                arm_label(data, TRACKING[1], method),
                arm_label(data, TRACKING[0], method),
                [(1.0, arms.get(data, TRACKING[1], method)), (-1.0, arms.get(data, TRACKING[0], method))],
            )
    if {"default", "reappearance"} <= set(datas):
        for method in methods:
            for configuration in TRACKING:
                terms = [
                    (1.0, arms.get("reappearance", configuration, method)),
                    (-1.0, arms.get("reappearance", DETECT, method)),
                    (-1.0, arms.get("default", configuration, method)),
                    (1.0, arms.get("default", DETECT, method)),
                ]
                add(
                    "reappearance vs default",
                    "gain over detect on reappearance − on default",
                    "reappearance − default",
                    method,
                    configuration,
                    f"reappearance:({configuration} − detect):{method}",
                    f"default:({configuration} − detect):{method}",
                    terms,
                )
    frames, families = [], {}
    for name, (planned, contrasts) in plans.items():
        if not planned:
            continue
        family = compare(contrasts, config)
        head = pd.DataFrame(
            [
                dict(
                    zip(
                        ("family", "comparison", "data", "method", "configuration", "arm_a", "arm_b"),
                        p,
                        strict=True,
                    )
                )
                for p in planned
            ]
        ).assign(split="test", metric="acc")
        frames.append(pd.concat([head, family.table], axis=1)[COLUMNS])
        families[name] = family
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
    return table, families


def sequence_rows(
    acc: np.ndarray, sequences: Sequence[str], seed: int, data: str, configuration: str, method: str
) -> list[dict]:
    """Per-sequence rows (:data:`SEQUENCE_COLUMNS`) of one run's test Acc per sequence."""
    return [
        {"data": data, "configuration": configuration, "method": method, "seed": seed, "split": "test",
         "sequence": name, "metric": "acc", "value": float(value)}
        for name, value in zip(sequences, acc, strict=True)
    ]  # fmt: skip
