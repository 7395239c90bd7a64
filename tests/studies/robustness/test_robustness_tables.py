"""The robustness tables and findings from hand-made seed-level rows: the tidy columns, the paired
differences (mean, std, sign agreement), the verdict rule and the generated text."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from uavfuse.errors import ConfigError
from uavfuse.studies.robustness.conditions import Condition, conditions
from uavfuse.studies.robustness.findings import (
    TOLERANCE,
    comparison_section,
    findings,
    fusion_section,
    signal_section,
    verdict,
)
from uavfuse.studies.robustness.tables import (
    TIDY_COLUMNS,
    paired_table,
    paired_tidy,
    robustness_table,
    robustness_tidy,
)

# per-seed Acc of ABF, DBF (λ = 1) and DBF-doc (λ = 1) in two conditions
ACC = {
    ("crossover", "infrared", 0): {
        "abf": [0.5, 0.6, 0.7],
        "dbf": [0.5, 0.6, 0.7],
        "dbf_doc": [0.5, 0.6, 0.7],
    },
    ("crossover", "infrared", 4): {
        "abf": [0.3, 0.4, 0.5],
        "dbf": [0.35, 0.42, 0.51],
        "dbf_doc": [0.2, 0.41, 0.5],
    },
}


def seed_rows() -> pd.DataFrame:
    rows = []
    for (corruption, modality, severity), methods in ACC.items():
        for method, values in methods.items():
            for seed, value in enumerate(values):
                head = dict(
                    seed=seed, corruption=corruption, modality=modality, severity=severity, split="test"
                )
                setting = dict(method=method, encoding="vacuous", **{"lambda": 1.0})
                rows.append({**head, **setting, "metric": "acc", "value": value})
                rows.append(
                    {**head, **setting, "metric": "conflict_p99", "value": 0.01 * severity + seed * 1e-3}
                )
                rows.append({**head, **setting, "metric": "conflict_max", "value": 0.02 * severity})
    return pd.DataFrame(rows)


def test_the_tidy_table_has_the_contract_columns_and_seed_statistics():
    tidy = robustness_tidy(seed_rows())
    assert list(tidy.columns) == TIDY_COLUMNS
    row = tidy[(tidy.method == "abf") & (tidy.severity == 4) & (tidy.metric == "acc")].iloc[0]
    assert row["mean"] == pytest.approx(0.4) and row["std"] == pytest.approx(0.1) and row["n"] == 3
    view = robustness_table(tidy)
    assert view.tidy is tidy and [b.title for b in view.blocks] == ["vacuous: infrared / crossover"]


def test_paired_differences_are_per_seed_with_sign_agreement():
    paired = paired_tidy(seed_rows())
    dbf = paired[
        (paired.comparison == "dbf_minus_abf") & (paired.severity == 4) & (paired.metric == "acc")
    ].iloc[0]
    diffs = np.array([0.05, 0.02, 0.01])
    assert dbf["mean"] == pytest.approx(diffs.mean()) and dbf["std"] == pytest.approx(diffs.std(ddof=1))
    assert dbf["n"] == 3 and dbf["sign_agree"] == 3
    doc = paired[
        (paired.comparison == "dbf_doc_minus_abf") & (paired.severity == 4) & (paired.metric == "acc")
    ].iloc[0]
    assert doc["mean"] == pytest.approx(np.mean([-0.1, 0.01, 0.0])) and doc["sign_agree"] == 1
    clean = paired[(paired.severity == 0) & (paired.metric == "acc")]
    assert (clean["mean"] == 0).all() and (clean["sign_agree"] == 3).all()  # all zero: every seed agrees
    assert "+0.0267 ± 0.0208 (3/3)" in paired_table(paired).blocks[0].rows[1][1].md


def test_the_verdict_rule():
    assert verdict(2 * TOLERANCE, 3, 3) == "beats" and verdict(-2 * TOLERANCE, 3, 3) == "loses"
    assert verdict(2 * TOLERANCE, 3, 2) == "ties"  # one seed disagrees
    assert verdict(TOLERANCE / 2, 3, 3) == "ties"  # too small
    assert verdict(float("nan"), 0, 0) == "ties"


def test_findings_say_where_dbf_beats_abf_and_by_how_much():
    rows = seed_rows()
    text = "\n".join(comparison_section(paired_tidy(rows)))
    assert "| DBF−ABF | vacuous | 1 | 1 | 1 | 0 | +0.0267 (infrared/crossover s4)" in text
    assert "DBF beats ABF under infrared/crossover s4 (vacuous, λ = 1): +0.0267 ± 0.0208, 3/3 seeds" in text
    assert "DBF-doc−ABF | vacuous | 1 | 0 | 2 | 0" in text
    full = findings(robustness_tidy(rows), paired_tidy(rows), None, {"seeds": "0, 1, 2"})
    assert (
        full.startswith("# Robustness findings")
        and "Largest C p99 under a corruption: infrared/crossover s4 0.041" in full
    )


def test_no_difference_anywhere_is_a_finding():
    abf = seed_rows().query("method == 'abf'")
    same = pd.concat([abf.assign(method=m) for m in ("abf", "dbf", "dbf_doc")], ignore_index=True)
    assert "No difference anywhere" in "\n".join(comparison_section(paired_tidy(same)))


def test_conditions_list_clean_first_and_name_bad_keys():
    conds = conditions({"visible": ["haze"], "both": ["offset"]}, [2, 4])
    assert conds == [Condition("visible", "haze", s) for s in (0, 2, 4)] + [
        Condition("both", "offset", s) for s in (0, 2, 4)
    ]
    assert Condition("both", "offset", 3).touched(("infrared", "visible")) == ("visible",)
    assert Condition("both", "dropout", 1).touched(("infrared", "visible")) == ("infrared", "visible")
    assert Condition("visible", "haze", 0).touched(("infrared", "visible")) == ()
    for bad, match in [
        ({"thermal": ["blur"]}, "degrade.corruptions.thermal: unknown scope"),
        ({"infrared": ["haze"]}, "degrade.corruptions.infrared: unknown corruption 'haze'"),
        ({}, "degrade.corruptions is empty"),
    ]:
        with pytest.raises(ConfigError, match=match):
            conditions(bad, [1])
    with pytest.raises(ConfigError, match="degrade.severities: 5"):
        conditions({"visible": ["haze"]}, [5])
    assert len(list(itertools.chain(conds))) == 6


def test_findings_name_where_fusion_falls_below_the_better_single_stream():
    rows = []
    acc = {0: {"ir": 0.8, "rgb": 0.7, "abf": 0.82}, 2: {"ir": 0.8, "rgb": 0.3, "abf": 0.5}}
    for severity, methods in acc.items():
        for method, value in methods.items():
            rows.append(
                dict(
                    corruption="occlusion",
                    modality="visible",
                    severity=severity,
                    split="test",
                    method=method,
                    encoding="vacuous",
                    metric="acc",
                    mean=value,
                    std=0.0,
                    n=3,
                    **{"lambda": 1.0},
                )
            )
    text = "\n".join(fusion_section(pd.DataFrame(rows)))
    assert "in 1 of 2 conditions; it falls below it in 1:" in text
    assert "- visible/occlusion s2: -0.300 (ABF 0.500 against IR 0.800)" in text


def test_findings_compare_u_as_a_failure_signal():
    rows = []
    for severity, diff in ((0, 0.0), (4, 0.12)):
        rows.append(
            dict(
                corruption="noise",
                modality="visible",
                severity=severity,
                split="test",
                comparison="dbf_minus_abf",
                encoding="objectness",
                metric="auroc_fail_u",
                mean=diff,
                std=0.01,
                n=3,
                sign_agree=3,
                **{"lambda": 1.0},
            )
        )
    text = "\n".join(signal_section(pd.DataFrame(rows)))
    assert "- DBF−ABF, objectness: mean +0.0600; largest: visible/noise s4 +0.120 (3/3 seeds)" in text
