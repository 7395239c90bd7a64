"""build_report end to end on a tiny fake study logged to a temporary sqlite MLflow store.

The study ("study"): seeds 0 and 1 of ir, rgb, dbf, dms (λ=1, θ auto, vacuous) with metrics
value = BASE[method] + 0.1·seed (−0.1 on test), a superseded older dbf seed-0 run with another Acc
variant (all metrics 0.1, must not count), a FAILED naive run, dbf at λ=0.5 (val metrics + 0.01), ir
and dbf under the objectness encoding (metrics − 0.05), a bench run and every artifact.
A second experiment ("bare") has one seed, no artifacts (attributes=missing), no bench and no parent.
"""

from __future__ import annotations

import time
from pathlib import Path

import mlflow
import numpy as np
import pandas as pd
import pytest
from mlflow.entities import Metric

from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evaluation.statistics import StatsConfig
from uavfuse.metrics import average_precision_from_iou
from uavfuse.report import build_report, collect_runs, select_runs
from uavfuse.report.collect import fetch_csvs

BASE = {"ir": 0.8, "rgb": 0.7, "dbf": 0.85, "dms": 0.88, "naive": 0.5}
NAMES = (
    "ap50", "map", "miou", "acc", "ause", "ece", "auroc_cls", "auroc_fail_u", "auroc_fail_sigma2",
    "precision", "recall", "specificity", "balanced_accuracy", "gate_median_signal", "gate_max_signal",
    "gate_active", "gate_active_grid", "theta_cls", "share_both", "share_one", "share_neither",
    "max_conflict", "max_conflict_both", "max_conflict_one", "max_conflict_neither", "fps",
    "common_acc", "common_ap50", "common_miou",
)  # fmt: skip
FPS = {"ir": 80.0, "rgb": 78.0, "dbf": 40.0, "dms": 39.0, "naive": 38.0}


def value(method: str, seed: int, split: str, name: str) -> float:
    base = BASE[method] + 0.1 * seed - (0.1 if split == "test" else 0.0)
    special = {
        "gate_active": {"ir": 0.0, "rgb": 1.0, "dbf": float(seed), "dms": 0.0, "naive": 0.0}[method],
        "gate_active_grid": {"ir": 0.0, "rgb": 1.0, "dbf": 1.0, "dms": 0.0, "naive": 1.0}[method],
        "fps": FPS[method] + seed,
        "theta_cls": 0.5 + 0.05 * seed,
        "share_both": 0.70 + 0.02 * seed,
        "share_one": 0.2,
        "share_neither": 0.1 - 0.02 * seed,
        "max_conflict": 1e-7 * (1 + seed),
        "max_conflict_both": 1e-7 * (1 + seed),
        "max_conflict_one": 0.0,
        "max_conflict_neither": 0.0,
        "auroc_fail_sigma2": base - 0.1 if method == "ir" else base + 0.05,
    }
    return special.get(name, base)


def metrics_of(method: str, seed: int, splits=("val", "test"), shift: float = 0.0) -> dict[str, float]:
    out = {f"{s}/{n}": value(method, seed, s, n) + shift for s in splits for n in NAMES}
    if method == "rgb" and seed == 1:
        out.pop("val/auroc_fail_u")
    return out


SEQUENCES = [f"seq{i}" for i in range(6)]
OFFSETS = np.array([-0.05, -0.03, -0.01, 0.01, 0.03, 0.05])  # sum to 0: the split's value is their mean


def candidates_of(method: str, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng([seed, len(method)])
    return pd.DataFrame(
        {"sequence": [SEQUENCES[i % 6] for i in range(30)], "score": rng.uniform(0, 1, 30).round(2),
         "hit": rng.uniform(0, 1, 30) < BASE[method]}
    )  # fmt: skip


def artifacts_of(method: str, seed: int) -> dict[str, pd.DataFrame]:
    f = np.linspace(0, 1, 11)
    bins = np.arange(10) / 10
    theta = np.round(np.arange(0.05, 0.951, 0.05), 2)
    out = {
        "curves/sparsification_test.csv": pd.DataFrame(
            {"fraction": f, "curve": 0.3 * (1 - f) + 0.02 * seed, "oracle": 0.3 * (1 - f) ** 2}
        ),
        "curves/reliability_val.csv": pd.DataFrame(
            {
                "bin_lo": bins,
                "bin_hi": bins + 0.1,
                "confidence": bins + 0.05,
                "accuracy": bins + 0.05 - 0.02 * seed,
                "count": [0] + [5] * 9,
            }
        ),
        "curves/theta_sweep_val.csv": pd.DataFrame(
            {"theta": theta, "acc": 0.7 - 0.1 * (theta < 0.3) + 0.01 * seed}
        ),
        "tables/candidates_test.csv": candidates_of(method, seed),
    }
    for split in ("val", "test"):
        out[f"tables/per_sequence_{split}.csv"] = pd.DataFrame(
            {"sequence": SEQUENCES, "acc": value(method, seed, split, "acc") + OFFSETS,
             "iou_sum": 10 * (value(method, seed, split, "miou") + OFFSETS), "present": 10,
             "common_acc": value(method, seed, split, "acc") + OFFSETS,
             "common_iou_sum": 10 * (value(method, seed, split, "miou") + OFFSETS), "common_present": 12}
        )  # fmt: skip
    if method in ("ir", "rgb", "dbf"):
        subsets = ["ALL", "TC", "FM", "OC", "TC:easy", "TC:hard"]
        out["tables/attributes_test.csv"] = pd.DataFrame(
            {"sequences": [8, 3, 3, 2, 3, 3], "frames": 30, "acc": BASE[method] + 0.1 * seed - 0.2,
             "ece": 0.1 + 0.01 * seed, "rho_u_iou": -BASE[method], "mean_u": 0.1},
            index=subsets,
        )  # fmt: skip
    if method in ("ir", "rgb"):
        ovl = 0.8 + 0.02 * seed if method == "ir" else 0.5 + 0.04 * seed
        out["tables/sigma2_size_val.csv"] = pd.DataFrame(
            {"size_lo": [0.7e-3, 3.8e-3, 5.4e-3], "size_hi": [3.8e-3, 5.4e-3, 30.4e-3], "frames": 10,
             "successes": 8, "failures": 2, "sigma2_success": 0.02 + 0.001 * seed, "sigma2_failure": 0.03,
             "ovl": ovl, "auroc": 0.6 if method == "ir" else 0.75},
            index=pd.Index(["small", "medium", "large"], name="bin"),
        )  # fmt: skip
        rng = np.random.default_rng(seed)
        out["curves/sigma2_val.csv"] = pd.DataFrame(
            {"sigma2": np.concatenate([rng.lognormal(-4, 0.5, 40), rng.lognormal(-3, 0.5, 15)]),
             "outcome": ["success"] * 40 + ["failure"] * 15}
        )  # fmt: skip
    return out


class Logger:
    def __init__(self, uri: str, folder: Path):
        self.client = mlflow.MlflowClient(uri)
        self.folder = folder
        self.clock = int(time.time() * 1000)

    def run(self, eid, tags, metrics=None, artifacts=None, status="FINISHED", params=None) -> str:
        self.clock += 1000
        run = self.client.create_run(eid, start_time=self.clock, tags=tags)
        rid = run.info.run_id
        for key, value in (params or {}).items():
            self.client.log_param(rid, key, value)
        if metrics:
            batch = [Metric(k, float(v), self.clock, 0) for k, v in metrics.items()]
            self.client.log_batch(rid, metrics=batch)
        for path, frame in (artifacts or {}).items():
            local = self.folder / rid / path
            local.parent.mkdir(parents=True, exist_ok=True)
            frame.to_csv(local, index=not isinstance(frame.index, pd.RangeIndex))
            self.client.log_artifact(rid, str(local), artifact_path=str(Path(path).parent))
        self.client.set_terminated(rid, status)
        return rid


def eval_tags(parent, method, seed, lam="1.0", **extra):
    tags = {
        "kind": "eval",
        "seed": str(seed),
        "fusion": method,
        "lambda": lam,
        "theta_cls": "auto",
        "encoding": "vacuous",
        "acc_variant": "antiuav",
        "dataset": "synthetic",
        "code_version": "c0de",
        "experiment": "study",
        "git_sha": "abc123",
        "mlflow.parentRunId": parent,
    }
    return {**tags, **extra}


PARAMS = {"eval.acc_variant": "antiuav", "eval.method": "dbf"}


EXPECTED = [{"seed": s, "fusion": m, "lambda": 1.0} for s in (0, 1, 2) for m in ("ir", "rgb", "dbf")]
EXPECTED.append({"seed": 0, "fusion": "naive"})


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    uri = f"sqlite:///{tmp / 'mlflow.db'}"
    log = Logger(uri, tmp / "staging")
    eid = log.client.create_experiment("study", artifact_location=str(tmp / "artifacts"))
    parent = log.run(eid, {"kind": "study"})
    ids = {}
    old = log.run(
        eid,
        eval_tags(parent, "dbf", 0, git_sha="old999", acc_variant="edtc"),
        {k: 0.1 for k in metrics_of("dbf", 0)},
        params={**PARAMS, "eval.acc_variant": "edtc"},
    )
    for method in ("ir", "rgb", "dbf", "dms"):
        for seed in (0, 1):
            ids[method, seed] = log.run(
                eid,
                eval_tags(parent, method, seed),
                metrics_of(method, seed),
                artifacts_of(method, seed),
                params={**PARAMS, "eval.method": method},
            )
    for method in ("ir", "dbf"):
        for seed in (0, 1):
            shifted = {k: v - 0.05 for k, v in metrics_of(method, seed).items()}
            log.run(eid, eval_tags(parent, method, seed, encoding="objectness"), shifted)
    failed = log.run(eid, eval_tags(parent, "naive", 0), status="FAILED")
    for seed in (0, 1):
        log.run(eid, eval_tags(parent, "dbf", seed, lam="0.5"), metrics_of("dbf", seed, ("val",), 0.01))
    bench = {"ir/params": 7.95e6, "ir/gflops": 28.4, "ir/fps_latency": 82.5, "ir/fps_throughput": 150.0,
             "dbf/params": 15.89e6, "dbf/gflops": 56.8, "dbf/fps_latency": 39.7, "dbf/fps_throughput": 75.0,
             "dual_single_ratio": 2.0, "fusion_time_share": 0.012}  # fmt: skip
    log.run(
        eid, {"kind": "bench", "device": "cpu", "input_hw": "512x640", "mlflow.parentRunId": parent}, bench
    )
    result = build_report(uri, "study", out_dir=tmp / "out" / "study", expected=EXPECTED)

    bare_id = log.client.create_experiment("bare", artifact_location=str(tmp / "artifacts_bare"))
    for method in ("ir", "dbf"):
        log.run(
            bare_id, eval_tags("", method, 0, attributes="missing", dataset="real"), metrics_of(method, 0)
        )
    bare = build_report(uri, "bare", out_dir=tmp / "out" / "bare")
    return {"uri": uri, "tmp": tmp, "result": result, "bare": bare, "parent": parent, "ids": ids,
            "old": old, "failed": failed, "client": log.client}  # fmt: skip


def read(result, key: str, ext: str):
    path = result.out_dir / "tables" / f"{key}.{ext}"
    return pd.read_csv(path) if ext == "csv" else path.read_text()


def cell(frame: pd.DataFrame, **where) -> pd.Series:
    mask = np.ones(len(frame), bool)
    for k, v in where.items():
        mask &= (frame[k] == v).to_numpy()
    assert mask.sum() == 1, where
    return frame[mask].iloc[0]


def test_every_table_in_all_three_formats(study):
    for result in (study["result"], study["bare"]):
        assert len(result.tables) == 12
        for key in result.tables:
            tex = read(result, key, "tex")
            assert all(s in tex for s in (r"\begin{tabular}", r"\toprule", r"\midrule", r"\bottomrule"))
            assert read(result, key, "md").count("|") > 2
            assert not read(result, key, "csv").empty
        assert result.report.exists()


def test_mean_std_match_hand_computed_values(study):
    result = study["result"]
    det = read(result, "tab1_detection", "csv")
    row = cell(det, split="val", method="ir", metric="ap50")
    assert row["mean"] == pytest.approx(0.85) and row["std"] == pytest.approx(np.std([0.8, 0.9], ddof=1))
    assert row["n"] == 2 and row["min"] == pytest.approx(0.8) and row["max"] == pytest.approx(0.9)
    assert "0.850 ± 0.071" in read(result, "tab1_detection", "md")
    assert r"$0.850 \pm 0.071$" in read(result, "tab1_detection", "tex")
    assert cell(det, split="test", method="rgb", metric="ause")["mean"] == pytest.approx(0.65)
    assert r"$\mathbf{0.6500 \pm 0.0707}$" in read(result, "tab1_detection", "tex")  # AUSE ↓, 4 decimals


def test_detection_table_names_its_setting_and_the_published_references(study):
    md = read(study["result"], "tab1_detection", "md")
    assert "Acc variant: antiuav" in md and "λ = 1, encoding vacuous" in md
    edtc = next(line for line in md.splitlines() if "EDTC (published; other protocol)" in line)
    assert edtc.startswith("| Test |") and "| 0.617 |" in edtc
    assert "| EDTC* (published; other protocol) | — | — | — | 0.634 | — |" in md
    det = read(study["result"], "tab1_detection", "csv")
    assert cell(det, method="EDTC*")["source"] == "published; other protocol"
    assert "own modality's labels" in md and "either modality" in md


def test_best_is_bold_and_dms_ap_is_daggered_not_ranked(study):
    md = read(study["result"], "tab1_detection", "md")
    dbf_val = next(line for line in md.splitlines() if "| DBF |" in line)
    dms_val = next(line for line in md.splitlines() if "| DMS |" in line)
    rgb_val = next(line for line in md.splitlines() if "| RGB |" in line)
    assert dbf_val.split(" | ")[2] == "**0.900 ± 0.071**"  # AP@0.5: best among ranked rows
    assert dms_val.split(" | ")[2] == "0.930 ± 0.071†"  # higher, but † and not ranked
    assert dms_val.split(" | ")[4] == "**0.930 ± 0.071**"  # mIoU of DMS is ranked and best
    assert rgb_val.split(" | ")[6] == "**0.7500 ± 0.0707** |"  # AUSE ↓: lowest is best
    assert rgb_val.count("**") == 2
    tex = read(study["result"], "tab1_detection", "tex")
    assert r"$\mathbf{0.900 \pm 0.071}$" in tex and r"$0.930 \pm 0.071^{\dagger}$" in tex
    presence = read(study["result"], "tab3_presence", "md")
    assert "| DMS |" not in presence
    rgb = next(line for line in presence.splitlines() if "| RGB |" in line)
    assert rgb.count("**") == 2  # only its ECE (lower is better) is best


def test_cells_with_fewer_seeds_are_marked(study):
    md = read(study["result"], "tab5_failure_auroc", "md")
    rgb = next(line for line in md.splitlines() if line.startswith("| RGB"))
    assert "0.700 ± — (n=1)" in rgb
    assert "n=2 seeds" in md
    ir = next(line for line in md.splitlines() if line.startswith("| IR"))
    assert "**0.850 ± 0.071**" in ir  # u beats σ̂² for IR (σ̂² = u − 0.1)


def test_missing_and_failed_runs_are_listed(study):
    result = study["result"]
    missing = pd.read_csv(result.out_dir / "missing_runs.csv", keep_default_na=False)
    absent = missing[missing["status"] == "missing"]
    assert sorted(zip(absent["seed"], absent["fusion"], strict=True)) == [(2, "dbf"), (2, "ir"), (2, "rgb")]
    failed = cell(missing, status="FAILED")
    assert failed["fusion"] == "naive" and failed["run_id"] == study["failed"]
    assert len(missing) == 4
    text = result.report.read_text()
    section = text.split("## Missing and failed runs")[1].split("## ")[0]
    assert study["failed"] in section and section.count("missing") >= 3
    # the bare experiment has no expected list and no failures
    assert "None: every expected run finished" in study["bare"].report.read_text()


def test_a_cell_counts_its_latest_run_and_lists_the_superseded(study):
    result = study["result"]
    det = read(result, "tab1_detection", "csv")
    row = cell(det, split="val", method="dbf", metric="ap50")
    assert row["n"] == 2 and row["mean"] == pytest.approx(0.9)  # the old edtc run (0.1) is not counted
    old = pd.read_csv(result.out_dir / "superseded_runs.csv")
    assert old["run_id"].tolist() == [study["old"]] and not (result.out_dir / "duplicates.csv").exists()
    assert old["kept_run_id"].tolist() == [study["ids"]["dbf", 0]] and old["git_sha"].tolist() == ["old999"]
    assert old["acc_variant"].tolist() == ["edtc"] and old["kept_acc_variant"].tolist() == ["antiuav"]
    assert old["changed"].tolist() == ["eval.acc_variant: edtc → antiuav"]
    assert study["old"] in result.report.read_text().split("## Superseded runs")[1]


def test_the_most_recently_requested_run_of_a_cell_counts(study, tmp_path):
    """A rerun that finds its identity done re-requests the older run: that one counts again."""
    log = Logger(study["uri"], tmp_path)
    eid = log.client.create_experiment("requeue", artifact_location=str(tmp_path / "artifacts"))
    first = log.run(eid, eval_tags("", "ir", 0), {"val/acc": 0.5})
    second = log.run(eid, eval_tags("", "ir", 0, acc_variant="edtc"), {"val/acc": 0.7})
    runs = collect_runs(study["uri"], "requeue")
    assert runs.evals.loc[runs.evals["counted"], "run_id"].tolist() == [second]
    log.client.set_tag(first, "requested_at", str(log.clock + 5000))
    runs = collect_runs(study["uri"], "requeue")
    assert runs.evals.loc[runs.evals["counted"], "run_id"].tolist() == [first]
    assert runs.superseded["run_id"].tolist() == [second]


def test_conflict_theta_and_size_tables(study):
    result = study["result"]
    conflict = read(result, "tab2_conflict", "csv")
    row = cell(conflict, situation="both")
    assert row["split"] == "test" and row["seeds"] == 2  # one value per seed, not per run
    assert row["share_min"] == pytest.approx(0.70) and row["share_max"] == pytest.approx(0.72)
    assert row["max_conflict"] == pytest.approx(2e-7)  # the max over frames and seeds
    md = read(result, "tab2_conflict", "md")
    assert "| Both streams detect | 70.0–72.0% | ≤ 2.0e-07 |" in md
    assert "| One stream detects | 20.0–20.0% | 0 |" in md and "test split" in md
    theta = read(result, "tab4_theta_sweep", "md")
    dbf = next(x for x in theta.splitlines() if x.startswith("| DBF"))
    assert "| active |" in dbf and "active in 1/2 seeds" in dbf  # over the grid vs at θ*
    assert dbf.count("inert") == 0 and "inert" in next(x for x in theta.splitlines() if x.startswith("| IR"))
    assert "0.53 ± 0.04" in theta
    size = read(result, "tab8_sigma2_size", "csv")
    gap = cell(size, modality="ir-rgb", bin="small", metric="ovl")
    assert gap["mean"] == pytest.approx(0.29) and gap["std"] == pytest.approx(np.std([0.3, 0.28], ddof=1))
    size_md = read(result, "tab8_sigma2_size", "md")
    assert "| IR | small | 0.7–3.8 | 16 | 4 | 0.021 ± 0.001 | 0.030 ± 0.000 |" in size_md
    assert "0.290 ± 0.014" in size_md


def test_attribute_table_and_its_not_available_path(study):
    attrs = read(study["result"], "tab6_attributes", "csv")
    row = cell(attrs, subset="TC", method="ir", metric="acc")
    assert row["mean"] == pytest.approx(0.65) and row["n"] == 2
    md = read(study["result"], "tab6_attributes", "md")
    assert "TC-Easy" in md and "Thermal crossover by difficulty" in md
    assert "**0.700 ± 0.071**" in next(x for x in md.splitlines() if x.startswith("| TC |"))  # DBF acc
    rows = [x.split(" | ")[0] for x in md.splitlines() if x.startswith("| ")][1:]
    assert rows[:4] == ["| ALL", "| TC", "| FM", "| OC*"]  # ALL first; OC has 2 sequences
    assert "| ALL | 8 |" in md and "* fewer than 3 sequences (OC)" in md and "Acc variant: antiuav" in md
    assert cell(attrs, subset="OC", method="ir", metric="acc")["few_sequences"]
    bare = study["bare"]
    assert read(bare, "tab6_attributes", "csv")["note"].tolist() == [
        "attribute labels not available for this dataset"
    ]
    assert "attribute labels not available for this dataset" in bare.report.read_text()


def test_efficiency_and_lambda_sweep(study):
    eff = read(study["result"], "tab7_efficiency", "md")
    assert "| IR | 7.95 | 28.40 | 80.5 ± 0.7 | 80.5 ± 0.7 | 82.5 | 150.0 |" in eff
    assert "GFLOPs @ 512x640" in eff and "device: cpu" in eff and "FPS (val)" in eff
    assert "| IR | — | — | 80.0 ± — | 80.0 ± — | — | — |" in read(study["bare"], "tab7_efficiency", "md")
    lam = read(study["result"], "lambda_sweep", "csv")
    assert sorted(lam["lambda"].unique().tolist()) == [0.5, 1.0]
    assert cell(lam, method="dbf", metric="ap50", **{"lambda": 0.5})["mean"] == pytest.approx(0.91)
    assert "fewer than two λ" in read(study["bare"], "lambda_sweep", "md")


def test_figures_written_or_skipped_with_a_note(study):
    result = study["result"]
    names = sorted(p.name for p in result.figures)
    assert names == ["reliability_val.png", "sigma2_by_outcome_val.png", "sparsification_test.png",
                     "theta_sweep_val.png"]  # fmt: skip
    for path in result.figures:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000
        assert f"figures/{path.name}" in result.report.read_text()
    bare = study["bare"]
    assert bare.figures == () and len(bare.skipped) == 4
    assert bare.report.read_text().count("_Skipped: no `curves/") == 4


def test_encoding_comparison_and_vs_study(study):
    result = study["result"]
    enc = read(result, "encoding_comparison", "csv")
    ir = cell(enc, split="val", method="ir", encoding="objectness", metric="acc")
    assert ir["mean"] == pytest.approx(0.8) and ir["n"] == 2  # (0.75 + 0.85) / 2
    assert cell(enc, split="val", method="ir", encoding="vacuous", metric="acc")["mean"] == pytest.approx(
        0.85
    )
    assert "fewer than two opinion encodings" in read(study["bare"], "encoding_comparison", "md")
    vs = pd.read_csv(result.out_dir / "vs_study.csv")
    row = cell(vs, table="Table 1", split="test", method="ir", metric="acc")
    assert row["study"] == 0.604 and row["ours"] == pytest.approx(0.75) and row["seeds"] == 2
    assert row["difference"] == pytest.approx(0.75 - 0.604)
    fps = cell(vs, table="Table 7", split="val", method="dbf", metric="fps")
    assert fps["study"] == 39.67 and fps["ours"] == pytest.approx(40.5)
    text = (result.out_dir / "vs_study.md").read_text()
    assert text.splitlines()[0].endswith(
        "synthetic stand-in: the shape is comparable, the absolute values are not"
    )
    assert "| Table 1 | test | IR | acc | 0.604 | 0.75 ± 0.071 | +0.146 |" in text
    assert "synthetic" not in (study["bare"].out_dir / "vs_study.md").read_text().splitlines()[0]


def test_report_logged_to_the_parent_run(study):
    result = study["result"]
    assert result.logged_to == study["parent"]
    logged = {f.path for f in study["client"].list_artifacts(study["parent"], "report")}
    assert {"report/report.md", "report/missing_runs.csv", "report/tables", "report/figures"} <= logged
    assert study["bare"].logged_to is None


def test_rebuild_replaces_the_folder_atomically(study):
    out = study["tmp"] / "out" / "bare"
    (out / "stale.txt").write_text("old")
    build_report(study["uri"], "bare", out_dir=out)
    assert not (out / "stale.txt").exists() and (out / "report.md").exists()
    assert sorted(p.name for p in out.parent.iterdir()) == ["bare", "study"]


def test_missing_experiment_or_store_is_a_config_error(study, tmp_path):
    with pytest.raises(ConfigError, match=r"'nope'.*sqlite:///"):
        build_report(study["uri"], "nope", out_dir=tmp_path / "x")
    ghost = tmp_path / "ghost.db"
    with pytest.raises(ConfigError, match="ghost.db"):
        collect_runs(f"sqlite:///{ghost}", "study")
    assert not ghost.exists() and not (tmp_path / "x").exists()


def test_selection_prefers_defaults_and_rejects_ambiguity(study):
    runs = collect_runs(study["uri"], "study")
    chosen = select_runs(runs)
    assert chosen.lambdas["dbf"] == "1.0" and chosen.encoding == "vacuous" and chosen.theta_cls == "auto"
    assert len(chosen.runs) == 8 and set(select_runs(runs, encoding="objectness").runs["fusion"]) == {
        "ir",
        "dbf",
    }
    assert set(select_runs(runs, lam=0.5).runs.query("fusion == 'dbf'")["lambda"]) == {"0.5"}
    with pytest.raises(ConfigError, match="lambda of dbf"):
        select_runs(runs, lam=2)


def test_bad_artifact_is_a_dataset_error_and_tracking_uri_is_restored(study):
    before = mlflow.get_tracking_uri() if mlflow.is_tracking_uri_set() else None
    runs = collect_runs(study["uri"], "study")
    ir = runs.evals[runs.evals["run_id"] == study["ids"]["ir", 0]]
    with pytest.raises(DatasetError, match=rf"{study['ids']['ir', 0]}.*attributes_test.csv.*'nope'"):
        fetch_csvs(runs, ir, "tables/attributes_test.csv", required=("acc", "nope"))
    assert fetch_csvs(runs, ir, "tables/absent.csv") == {}
    assert (mlflow.get_tracking_uri() if mlflow.is_tracking_uri_set() else None) == before


def test_experiment_without_runs_reports_every_table_as_empty(study, tmp_path):
    study["client"].create_experiment("empty", artifact_location=str(tmp_path / "artifacts"))
    result = build_report(
        study["uri"], "empty", out_dir=tmp_path / "empty", expected=[{"seed": 0, "fusion": "ir"}]
    )
    assert result.missing[["seed", "fusion", "status"]].values.tolist() == [[0, "ir", "missing"]]
    for key in result.tables:
        assert "note" in read(result, key, "csv").columns
    assert result.figures == () and result.logged_to is None


def test_differences_rows_intervals_and_verdicts(study):
    diff = read(study["result"], "differences", "csv")
    assert set(diff.columns) >= {
        "split",
        "metric",
        "arm_a",
        "arm_b",
        "mean",
        "ci_lo",
        "ci_hi",
        "q",
        "verdict",
    }
    fused = diff[diff.comparison.str.startswith("fused vs better single")]
    # IR is the better single stream on val for every metric (BASE 0.8 against 0.7); DBF and DMS against it
    assert set(fused.arm_b) == {"ir/1.0/vacuous"}
    assert set(fused.arm_a) == {"dbf/1.0/vacuous", "dms/1.0/vacuous"}
    acc = cell(fused, arm_a="dbf/1.0/vacuous", metric="acc")
    common = cell(fused, arm_a="dbf/1.0/vacuous", metric="common_miou")  # Σ IoU over 12 present frames each
    assert common["comparison"] == "fused vs better single, common GT"
    assert common["mean"] == pytest.approx(10 * 0.05 / 12)
    # every (seed, sequence) cell differs by exactly 0.85 − 0.8: a zero-width interval and p = 0
    assert acc["mean"] == pytest.approx(0.05) and acc["ci_lo"] == pytest.approx(0.05)
    assert acc["ci_hi"] == pytest.approx(0.05) and acc["verdict"] == "better"
    # DBF's six rows and its six against the other stream (RGB) are the headline family (m = 12 > Bα/20 = 10:
    # p from the normal approximation, 0 for a zero-width interval); DMS's six are the main family
    assert acc["family"] == "headline" and acc["q"] == 0.0
    assert set(fused[fused.arm_a == "dms/1.0/vacuous"].family) == {"main"}
    assert (diff.family == "headline").sum() == 12 and list(diff.family[:12]) == ["headline"] * 12
    other = diff[diff.comparison.str.startswith("fused vs other single")]
    assert set(other.arm_a) == {"dbf/1.0/vacuous"} and set(other.arm_b) == {"rgb/1.0/vacuous"}
    assert len(other) == 6 and set(other.family) == {"headline"}
    ap = cell(fused, arm_a="dms/1.0/vacuous", metric="ap50")
    by_seed = []
    for seed in (0, 1):
        a, b = candidates_of("dms", seed), candidates_of("ir", seed)
        by_seed.append(
            average_precision_from_iou(a.hit.astype(float), a.score, 60, [0.5])[0]
            - average_precision_from_iou(b.hit.astype(float), b.score, 60, [0.5])[0]
        )
    assert ap["mean"] == pytest.approx(np.mean(by_seed), abs=1e-12)
    assert ap["ci_lo"] <= ap["mean"] <= ap["ci_hi"]
    for r in diff.to_dict("records"):  # every verdict agrees with its row
        if r["verdict"] == "better":
            assert r["ci_lo"] > 0 and r["q"] < 0.05
        if r["verdict"] == "equivalent":
            assert -0.01 <= r["ci_lo"] and r["ci_hi"] <= 0.01
    # the λ = 0.5 and objectness runs log no per-sequence numbers: no row for them
    assert set(diff.comparison) == {
        "fused vs better single",
        "fused vs better single, common GT",
        "fused vs other single",
        "fused vs other single, common GT",
    }
    md = read(study["result"], "differences", "md")
    assert "Holm-adjusted over the m = 12 headline comparisons" in md and "two-way bootstrap" in md
    assert "Holm-adjusted over the m = 6 main comparisons" in md
    summary = study["result"].summary()
    assert "DBF − IR (the better single stream on val), test acc = +0.0500" in summary
    assert "DBF − IR (the better single stream on val), test acc, common GT = +0.0500" in summary
    assert "DBF − RGB (the other single stream on val), test acc = " in summary


def test_small_family_reads_p_from_the_bootstrap(study):
    result = build_report(
        study["uri"], "study", out_dir=study["tmp"] / "out" / "big_b", stats=StatsConfig(replicates=4800),
        log_to_parent=False,
    )  # fmt: skip
    diff = read(result, "differences", "csv")
    row = cell(diff, arm_a="dms/1.0/vacuous", metric="acc")
    assert row["q"] == pytest.approx(6 * 2 / 4801)  # B ≥ 20·m/α: p = 2/(B + 1), Holm × 6 (main family)


def test_per_sequence_numbers_recompute_the_split_values(study):
    per = pd.read_csv(study["result"].out_dir / "per_sequence.csv")
    assert list(per.columns) == [
        "split",
        "method",
        "lambda",
        "encoding",
        "seed",
        "sequence",
        "metric",
        "value",
    ]
    acc = per[(per.metric == "acc") & (per.split == "test")]
    means = acc.groupby(["method", "seed"])["value"].mean()
    assert means["dbf", 1] == pytest.approx(value("dbf", 1, "test", "acc"))
    assert set(per.metric) == {"acc", "miou", "present_frames"}


def test_a_study_without_per_sequence_numbers_says_so(study):
    text = read(study["bare"], "differences", "md")
    assert "rerun the evaluations" in text
