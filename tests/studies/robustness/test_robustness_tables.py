"""The robustness tables and findings from hand-made seed-level rows: the tidy columns, the paired
differences (mean, std, sign agreement), the comparisons with intervals, and every sentence template of
the findings fed each verdict."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest
from record_factory import theta_frames

from uavfuse.errors import ConfigError
from uavfuse.evaluation.scoring import calibrated_thetas
from uavfuse.evaluation.statistics import Family, StatsConfig
from uavfuse.fusion.methods import Method, stream_conflict
from uavfuse.studies.robustness.conditions import Condition, conditions
from uavfuse.studies.robustness.differences import COLUMNS, differences, sequence_frame
from uavfuse.studies.robustness.evaluate import METRICS, condition_rows
from uavfuse.studies.robustness.findings import (
    comparison_section,
    findings,
    fusion_section,
    sanity_section,
    signal_section,
    theta_section,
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


STATS = StatsConfig(replicates=1000)
SEQUENCES = [f"s{i:02d}" for i in range(20)]


def per_sequence(acc: dict, tuned: dict | None = None) -> pd.DataFrame:
    """Per-sequence Acc frames as the evaluation makes them: ``acc[(corruption, modality, severity)]
    [method]`` is an array [seeds × sequences]; ``tuned``, keyed alike, the Acc at the condition-val θ
    where it differs from ``acc``."""
    parts = []
    for (corruption, modality, severity), methods in acc.items():
        for method, values in methods.items():
            at_condition_theta = (tuned or {}).get((corruption, modality, severity), {}).get(method, values)
            for seed, (row, row_tuned) in enumerate(zip(values, at_condition_theta, strict=True)):
                parts.append(
                    pd.DataFrame(
                        {
                            "method": method,
                            "encoding": "vacuous",
                            "lambda": 1.0,
                            "sequence": SEQUENCES,
                            "acc": row,
                            "common_acc": row,
                            "acc_condition_theta": row_tuned,
                            "seed": seed,
                            "corruption": corruption,
                            "modality": modality,
                            "severity": severity,
                            "split": "test",
                        }
                    )
                )
    return sequence_frame(parts)


def _hand_study():
    rng = np.random.default_rng(0)
    abf = rng.uniform(0.4, 0.8, (3, 20))
    ir = abf - 0.2 + rng.normal(0, 0.01, (3, 20))
    acc = {
        ("crossover", "infrared", 0): {"abf": abf, "dbf": abf, "dbf_doc": abf, "ir": ir + 0.2, "rgb": ir},
        ("crossover", "infrared", 4): {
            "abf": abf - 0.1,
            "dbf": abf - 0.1 + 0.05 + rng.normal(0, 0.005, (3, 20)),  # large and consistent: better
            "dbf_doc": abf - 0.1 + rng.normal(0, 0.2, (3, 20)),  # noisy: inconclusive
            "ir": ir - 0.3,
            "rgb": ir,
        },
        ("haze", "visible", 0): {"abf": abf, "dbf": abf, "dbf_doc": abf, "ir": ir + 0.2, "rgb": ir},
    }
    choice = pd.DataFrame(
        [
            {"seed": s, "method": m, "encoding": "vacuous", "value": v}
            for s in range(3)
            for m, v in (("ir", 0.7), ("rgb", 0.6))
        ]
    )
    # ABF under the crossover gains 0.08 from a θ calibrated on the corrupted val split
    tuned = {("crossover", "infrared", 4): {"abf": abf - 0.02 + rng.normal(0, 0.005, (3, 20))}}
    return differences(per_sequence(acc, tuned), choice, ["vacuous"], [1.0], STATS)


def test_differences_per_condition_with_the_clean_frames_once():
    table, families = _hand_study()
    assert list(table.columns) == COLUMNS
    dbf = table[(table.family == "dbf vs abf") & (table.comparison == "dbf − abf")].set_index("corruption")
    assert set(dbf.index) == {"clean", "crossover"}  # haze s0 is the same clean frames: counted once
    assert dbf.loc["clean", "verdict"] == "equivalent" and dbf.loc["crossover", "verdict"] == "better"
    doc = table[(table.comparison == "dbf_doc − abf") & (table.severity == 4)].iloc[0]
    assert doc["verdict"] == "inconclusive"
    fused = table[table.family == "fused vs better single"]
    assert set(fused.arm_b) == {"ir/1.0/vacuous"}  # IR has the higher clean val Acc
    assert families["dbf vs abf"].m == 4 and families["fused vs better single"].m == 2
    theta = table[table.family == "condition θ vs clean θ"].set_index(["corruption", "comparison"])
    assert families["condition θ vs clean θ"].m == 10  # {clean, crossover s4} × 5 methods
    gain = theta.loc[("crossover", "abf: θ from condition val − θ from clean val")]
    assert gain["verdict"] == "better" and gain["mean"] == pytest.approx(0.08, abs=0.005)
    assert gain["arm_a"] == "abf/1.0/vacuous @ condition-val θ" and gain["arm_b"].endswith("@ clean-val θ")
    assert (theta.drop(index=gain.name).verdict == "equivalent").all()  # the same Acc at both θ
    sanity = table[table.family == "sanity"].iloc[0]
    assert sanity["comparison"] == "ir: severity 4 − clean" and sanity["verdict"] == "worse"
    assert sanity["mean"] == pytest.approx(-0.5)  # ir − 0.3 against the clean ir + 0.2


def _diff(family: str, verdicts: list[str], arm_a="dbf/1.0/vacuous", arm_b="abf/1.0/vacuous") -> pd.DataFrame:
    means = {"better": 0.05, "worse": -0.04, "equivalent": 0.001, "inconclusive": 0.003}
    rows = []
    for i, v in enumerate(verdicts):
        m = means[v]
        half = 0.002 if v in ("better", "worse", "equivalent") else 0.02
        rows.append(
            {
                "family": family,
                "comparison": "dbf − abf" if family == "dbf vs abf" else "abf − ir (chosen on clean val)",
                "corruption": "noise",
                "modality": "visible",
                "severity": i + 1,
                "split": "test",
                "metric": "acc",
                "arm_a": arm_a,
                "arm_b": arm_b,
                "mean": m,
                "ci_lo": m - half,
                "ci_hi": m + half,
                "se": half / 2,
                "p": 0.001,
                "q": 0.004 if v in ("better", "worse") else 0.6,
                "verdict": v,
                "n_seeds": 3,
                "n_sequences": 20,
            }
        )
    return pd.DataFrame(rows, columns=COLUMNS)


FAMILY = Family(pd.DataFrame(), 4, "normal approximation")


@pytest.mark.parametrize(
    ("verdicts", "expected"),
    [
        (
            ["better"],
            "- dbf/1.0/vacuous − abf/1.0/vacuous under visible/noise s1 = +0.0500 [+0.0480, +0.0520], better",
        ),
        (["worse"], "under visible/noise s1 = -0.0400 [-0.0420, -0.0380], worse, q = 0.004"),
        (
            ["equivalent", "equivalent"],
            "of the m = 4 comparisons, 2 are equivalent (interval inside ±0.01) and 0",
        ),
        (["inconclusive"], "0 are equivalent (interval inside ±0.01) and 1 inconclusive."),
        (["better", "worse", "equivalent", "inconclusive"], "| DBF − ABF | vacuous | 1 | 1 | 1 | 1 | 1 |"),
    ],
)
def test_comparison_section_states_each_verdict(verdicts, expected):
    text = "\n".join(comparison_section(_diff("dbf vs abf", verdicts), FAMILY, STATS))
    assert expected in text
    assert "Holm-adjusted over the m = 4" in text
    if "better" in verdicts or "worse" in verdicts:
        assert "No condition where" not in text


@pytest.mark.parametrize(
    ("verdicts", "expected"),
    [
        (["better"], "better in 1, equivalent in 0, inconclusive in 0, worse in 0."),
        (["worse"], "  - ABF − IR under visible/noise s1 = -0.040 [-0.042, -0.038], worse, q = 0.004"),
        (["equivalent"], "better in 0, equivalent in 1, inconclusive in 0, worse in 0."),
        (["inconclusive"], "better in 0, equivalent in 0, inconclusive in 1, worse in 0."),
        (
            ["worse", "better", "inconclusive"],
            "over 3 conditions: better in 1, equivalent in 0, inconclusive in 1",
        ),
    ],
)
def test_fusion_section_states_each_verdict(verdicts, expected):
    rows = _diff("fused vs better single", verdicts, "abf/1.0/vacuous", "ir/1.0/vacuous")
    text = "\n".join(fusion_section(rows, FAMILY, STATS))
    assert expected in text and "ABF − IR (the better single stream on clean val)" in text


@pytest.mark.parametrize(
    ("shift", "state"), [(0.0, "(untouched)"), (0.02, "(changed: the corruption reaches")]
)
def test_sanity_section_computes_its_checks(shift, state):
    tidy = pd.DataFrame(
        [
            {
                "corruption": "crossover",
                "modality": "infrared",
                "severity": sev,
                "split": "test",
                "method": "rgb",
                "encoding": "vacuous",
                "lambda": 1.0,
                "metric": "acc",
                "mean": 0.6 + (shift if sev else 0),
                "std": 0.0,
                "n": 3,
            }
            for sev in (0, 4)
        ]
    )
    rows = _diff("sanity", ["worse"], "ir/1.0/vacuous", "ir/1.0/vacuous")
    text = "\n".join(sanity_section(tidy, rows, STATS))
    assert "- ir/1.0/vacuous Acc under visible/noise s1 − clean = -0.040 [-0.042, -0.038], worse" in text
    assert state in text


def test_theta_section_counts_the_corrupted_conditions_and_states_the_clean_control():
    table, families = _hand_study()
    text = "\n".join(theta_section(table, families["condition θ vs clean θ"], STATS))
    assert "Holm-adjusted over the m = 10" in text
    assert "| ABF | vacuous | 1 | 0 | 0 | 0 |" in text and "| IR | vacuous | 0 | 1 | 0 | 0 |" in text
    assert "- ABF (vacuous), condition-val θ − clean-val θ = +0.000 [+0.000, +0.000], equivalent" in text
    assert (
        "- abf: θ from condition val − θ from clean val (vacuous) under infrared/crossover s4 = +0.08" in text
    )
    assert theta_section(table[table.family != "condition θ vs clean θ"], None, STATS) == []


def test_signal_section_draws_no_conclusion():
    paired = pd.DataFrame({"metric": ["auroc_fail_u"], "mean": [0.1]})
    assert "draws no conclusion" in "\n".join(signal_section(paired))
    assert signal_section(pd.DataFrame({"metric": ["acc"], "mean": [0.1]})) == []


def test_findings_put_the_sections_together():
    rows = seed_rows()
    table, families = _hand_study()
    text = findings(
        robustness_tidy(rows), paired_tidy(rows), table, families, STATS, None, {"seeds": "0, 1, 2"}
    )
    assert text.startswith("# Robustness findings")
    assert "Largest C p99 under a corruption: infrared/crossover s4 0.041" in text
    assert "## DBF and DBF-doc against ABF (test Acc)" in text and "## Sanity checks" in text
    assert "beats" not in text and "ties" not in text


def test_condition_rows_score_the_condition_theta_beside_the_clean_one():
    # IR's Acc is 0.3 at θ ≤ 0.32 (the true detection's u) and 1 for θ in (0.32, 0.6]
    paired = theta_frames(0.6)
    ir = Method("ir")
    conflicts = {"vacuous": stream_conflict(paired, "vacuous")}
    assert calibrated_thetas(paired, [ir], {}, "antiuav") == {ir: 0.6}  # the largest of the best θ
    rows, sequences = condition_rows(paired, {ir: 0.3}, {}, "antiuav", conflicts, {ir: 0.6})
    value = {r["metric"]: r["value"] for r in rows}
    assert value["acc"] == pytest.approx(0.3) and value["acc_condition_theta"] == pytest.approx(1.0)
    assert (value["theta_cls"], value["theta_cls_condition"]) == (0.3, 0.6)
    assert sequences.acc_condition_theta.tolist() == pytest.approx([1.0])
    without, _ = condition_rows(paired, {ir: 0.3}, {}, "antiuav", conflicts)
    assert {r["metric"] for r in without} == set(METRICS)  # the N-view section has one θ
