"""End to end through the console script, in-process: the robustness study on the smoke study's main
job (a copy of the session's shared one, ``smoke_study``) records the corrupted streams, trains nothing
and writes its report.
"""

import pandas as pd
import pytest
from smoke_study import artifact_dirs, new_stages, runs
from study_factory import run_cli as uavfuse

pytestmark = pytest.mark.slow


ROBUSTNESS = (
    "run",
    "experiment=smoke",
    "task=robustness",
    "degrade=[infrared,both]",
    "degrade.severities=[4]",
    "robustness.encodings=[vacuous]",
    "robustness.frame_stride=2",
)


def test_the_robustness_study_reuses_the_main_job_and_writes_its_report(main_job, capsys):
    trained = set(artifact_dirs(main_job))
    uavfuse(*ROBUSTNESS)
    built = set(artifact_dirs(main_job))
    stages = new_stages(main_job, trained)
    assert stages == {"records"}  # the corrupted streams' records; nothing trained
    out = main_job / "reports" / "robustness"
    tidy = pd.read_csv(out / "tables" / "robustness.csv")
    assert list(tidy.columns) == [
        "corruption",
        "modality",
        "severity",
        "split",
        "method",
        "encoding",
        "lambda",
        "metric",
        "mean",
        "std",
        "n",
    ]
    assert set(zip(tidy.modality, tidy.corruption, strict=True)) == {
        ("infrared", n) for n in ("crossover", "noise", "blur", "decoys", "dropout")
    } | {("both", "offset"), ("both", "dropout")}
    assert set(tidy.severity) == {0, 4} and set(tidy.split) == {"test"} and set(tidy.n) <= {0, 2}
    assert (tidy[tidy.metric == "acc"].n == 2).all()  # C p99 is undefined where no pair ever detects
    assert {"acc", "ap50", "ece", "conflict_p99", "u_fused_median", "acc_condition_theta"} <= set(tidy.metric)
    theta = tidy[tidy.metric.isin(["theta_cls", "theta_cls_condition"])].pivot_table(
        index=["corruption", "modality", "severity", "method", "lambda"], columns="metric", values="mean"
    )
    assert theta.theta_cls.groupby(["method", "lambda"]).nunique().eq(1).all()  # one clean θ per setting
    assert set(tidy[tidy.method == "dbf"]["lambda"]) == {0.25, 1.0, 4.0}
    # an infrared corruption leaves the RGB stream's own metrics exactly as clean
    rgb = tidy[(tidy.method == "rgb") & (tidy.modality == "infrared")].set_index(
        ["corruption", "metric", "severity"]
    )
    clean, corrupted = rgb.xs(0, level="severity")["mean"], rgb.xs(4, level="severity")["mean"]
    pd.testing.assert_series_equal(clean, corrupted, check_exact=True, check_names=False)
    # severity 0 is the same clean records under every corruption: its rows agree across corruptions
    cell = ["method", "encoding", "lambda", "metric"]
    per_corruption = [
        rows.set_index(cell)["mean"].sort_index()
        for _, rows in tidy[tidy.severity == 0].groupby(["modality", "corruption"])
    ]
    for rows in per_corruption[1:]:
        pd.testing.assert_series_equal(rows, per_corruption[0])
    paired = pd.read_csv(out / "tables" / "paired_differences.csv")
    assert set(paired.comparison) == {"dbf_minus_abf", "dbf_doc_minus_abf"} and "sign_agree" in paired
    views = pd.read_csv(out / "tables" / "n_views.csv")
    assert set(views.views) == {"2 streams", "3 views (+visible_haze)"} and set(views.method) == {
        "abf",
        "dbf_doc",
    }
    for name in ("robustness", "paired_differences", "n_views"):
        assert (out / "tables" / f"{name}.md").is_file() and (out / "tables" / f"{name}.tex").is_file()
    assert sorted(p.name for p in (out / "figures").glob("*.png")) == [
        "acc_severity_vacuous.png",
        "conflict_distribution_vacuous.png",
        "u_fused_right_wrong.png",
    ]
    findings = (out / "findings.md").read_text()
    assert "## DBF and DBF-doc against ABF" in findings and "## N views" in findings
    diff = pd.read_csv(out / "tables" / "differences.csv")
    assert {"corruption", "modality", "severity", "arm_a", "arm_b", "mean", "ci_lo", "ci_hi", "q"} <= set(
        diff
    )
    assert set(diff.family) >= {"dbf vs abf", "fused vs better single", "condition θ vs clean θ"}
    better = diff[diff.verdict == "better"]
    assert ((better.ci_lo > 0) & (better.q < 0.05)).all()
    per_sequence = pd.read_csv(out / "per_sequence.csv")
    assert set(per_sequence.metric) == {"acc", "common_acc", "acc_condition_theta"}
    assert per_sequence.sequence.nunique() >= 1
    assert "## θ_cls from the condition's val split" in findings
    assert len(runs(main_job, "smoke", "robustness")) == 1
    # a rerun computes nothing again
    capsys.readouterr()
    uavfuse(*ROBUSTNESS)
    assert "records     starts" not in capsys.readouterr().out and set(artifact_dirs(main_job)) == built
