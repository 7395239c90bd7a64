"""evaluate_method on hand-made records, and its MLflow child run with identity-based skipping."""

import itertools

import numpy as np
import pytest
import torch
from mlflow.tracking import MlflowClient
from record_factory import GT, SHIFT, make_records, theta_frames

from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evaluation import evaluate_method, evaluate_records
from uavfuse.evaluation.analyses import (
    attribute_breakdown,
    conflict_taxonomy,
    sigma2_by_outcome,
    size_stratified_sigma2,
)
from uavfuse.evaluation.job import evaluate_paired
from uavfuse.evaluation.scoring import belief_calibration, calibrated_thetas, score_candidates
from uavfuse.evaluation.version import PACKAGE, code_version, source_files
from uavfuse.fusion.methods import Method, apply_method
from uavfuse.records.paired import pair_records
from uavfuse.records.schema import validate_records
from uavfuse.workflow.mlflow_runs import (
    end_run,
    ensure_experiment,
    finished_run,
    log_evaluation,
    mark_requested,
    run_identity,
    start_run,
)


def _split(seq):
    ir = make_records(
        [(GT, (GT, 0.9, 0.0, 0.02, 0.9)), (GT, (SHIFT, 0.6, 0.1, 0.05, 0.8)), (None, None), (GT, None)], seq
    )
    rgb = make_records(
        [(GT, (SHIFT, 0.8, 0.1, 0.04, 0.9)), (GT, (GT, 0.7, 0.0, 0.01, 0.9)), (None, None), (GT, None)], seq
    )
    return pair_records({"infrared": ir, "visible": rgb})


@pytest.fixture(scope="module")
def splits():
    return {"val": _split("a"), "test": _split("b")}


def test_evaluate_method_calibrates_on_val_and_reports_every_split(splits):
    ev = evaluate_method(splits, Method("dbf"))
    # frame 3 is present but neither stream detects: one miss of three present frames
    expected_acc = (1 + 1 + 1 + 0) / 4 - 0.2 * (1 / 3) ** 0.3
    assert ev.metrics["test/acc"] == pytest.approx(expected_acc)
    assert ev.metrics["test/share_both"] == pytest.approx(0.5)
    assert ev.metrics["test/share_neither"] == pytest.approx(0.5)
    assert {"curves/theta_sweep_val", "curves/sparsification_test", "curves/reliability_val"} <= set(
        ev.tables
    )
    assert not ev.has_attributes


def test_single_stream_evaluation_has_size_tables(splits):
    ev = evaluate_method(splits, Method("ir"), theta=0.5)
    assert "tables/sigma2_size_test" in ev.tables and "curves/sigma2_val" in ev.tables
    assert "curves/theta_sweep_val" not in ev.tables
    with pytest.raises(ConfigError, match="theta_cls"):
        evaluate_method(splits, Method("ir"), theta=1.5)
    with pytest.raises(ConfigError, match="val"):
        evaluate_method({"test": splits["test"]}, Method("ir"))


def test_evaluation_run_is_logged_and_identity_found(splits, tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    exp = ensure_experiment(uri, "unit", tmp_path / "mlartifacts")
    assert ensure_experiment(uri, "unit") == exp
    parent = start_run(uri, exp, "study", {"kind": "study"})
    tags = {"seed": "0", "fusion": "abf", "lambda": "1.0", "theta_cls": "auto", "encoding": "vacuous"}
    settings = {"method": "abf", "acc_variant": "antiuav"}
    tags["identity"] = run_identity("unit", 0, settings, {"val/infrared": "k1"}, "v1")
    assert finished_run(uri, exp, tags["identity"]) is None
    run_id = log_evaluation(
        uri,
        exp,
        evaluate_method(splits, Method("abf")),
        tags=tags,
        params={"eval": {"x": [1, 2]}},
        parent_run_id=parent,
    )
    end_run(uri, parent)
    assert finished_run(uri, exp, tags["identity"]) == run_id
    run = MlflowClient(uri).get_run(run_id)
    assert run.data.tags["kind"] == "eval" and run.data.tags["mlflow.parentRunId"] == parent
    assert run.data.tags["attributes"] == "missing" and int(run.data.tags["requested_at"]) > 0
    assert np.isfinite(run.data.metrics["test/acc"]) and run.data.params["eval.x"] == "[1, 2]"
    assert run.info.run_name == "eval-abf-s0-lam1.0-vacuous-theta-auto"
    files = {f.path for f in MlflowClient(uri).list_artifacts(run_id, "curves")}
    assert "curves/sparsification_test.csv" in files
    figures = {f.path for f in MlflowClient(uri).list_artifacts(run_id, "figures")}
    assert "figures/reliability_val.png" in figures
    stamped = int(run.data.tags["requested_at"])
    mark_requested(uri, run_id)
    assert int(MlflowClient(uri).get_run(run_id).data.tags["requested_at"]) >= stamped


def test_identity_changes_with_every_input():
    base = ("unit", 0, {"method": "abf", "acc_variant": "antiuav"}, {"val/infrared": "k1"}, "v1")
    variants = [
        ("other", *base[1:]),
        (base[0], 1, *base[2:]),
        (*base[:2], {"method": "abf", "acc_variant": "edtc"}, *base[3:]),
        (*base[:3], {"val/infrared": "k2"}, base[4]),
        (*base[:4], "v2"),
    ]
    identities = {run_identity(*base)} | {run_identity(*v) for v in variants}
    assert len(identities) == 6 and run_identity(*base) == run_identity(*base)


def test_code_version_covers_the_evaluation_sources():
    names = {p.relative_to(PACKAGE).as_posix() for p in source_files()}
    assert {
        "evaluation/scoring.py",
        "metrics/antiuav.py",
        "evidential/fusion.py",
        "fusion/methods.py",
    } <= names
    assert not any(n.startswith(("report/", "stages/", "detector/")) for n in names)
    assert len(code_version()) == 16 and code_version() == code_version()


# --- the study's protocol on hand-built records ---------------------------------------------------------
BOX_08 = (10.0, 10.0, 10.0, 8.0)  # IoU with GT = 80 / 100


def _protocol_case():
    """20 frames of one sequence. IR: present and detected exactly on all (σ̂² 0.05). RGB: present on 16
    frames, detected there with IoU 0.8 (σ̂² 0.01); absent on the last 4 and correctly not detected."""
    ir = make_records([(GT, (GT, 0.9, 0.0, 0.05, 0.9))] * 20)
    rgb = make_records([(GT, (BOX_08, 0.9, 0.0, 0.01, 0.9))] * 16 + [(None, None)] * 4)
    return {"infrared": ir, "visible": rgb}


def test_a_single_stream_is_scored_on_its_own_modality():
    records = _protocol_case()
    rgb = evaluate_records(records, "rgb", theta_cls=0.5)
    # own GT: 16 present frames at IoU 0.8, 4 absent frames correctly empty, no miss
    assert rgb["acc"] == pytest.approx((16 * 0.8 + 4) / 20)
    assert rgb["ap50"] == pytest.approx(1.0) and rgb["miou"] == pytest.approx(0.8)
    assert rgb["precision"] == rgb["recall"] == rgb["specificity"] == rgb["balanced_accuracy"] == 1.0
    # ECE: 16 frames P(uav) = 0.95, correct; 4 vacuous frames predict background at 0.5, correct
    assert rgb["ece"] == pytest.approx((16 * 0.05 + 4 * 0.5) / 20)
    # what "present in either modality" would have charged RGB with: 4 misses of 20 present frames
    either = (16 * 0.8) / 20 - 0.2 * (4 / 20) ** 0.3
    assert either == pytest.approx(0.5166, abs=1e-4) and rgb["acc"] - either > 0.3
    ir = evaluate_records(records, "ir", theta_cls=0.5)
    assert ir["acc"] == pytest.approx(1.0) and ir["ap50"] == pytest.approx(1.0)


def test_a_fused_method_is_scored_on_either_modality():
    abf = evaluate_records(_protocol_case(), "abf", theta_cls=0.5)
    # present on all 20 (IR); DMS takes RGB's box (lower σ̂²) on 16 frames, IR's exact box on 4
    assert abf["acc"] == pytest.approx((16 * 0.8 + 4 * 1.0) / 20)
    assert abf["miou"] == pytest.approx((16 * 0.8 + 4) / 20) and abf["ap50"] == pytest.approx(1.0)
    assert abf["recall"] == 1.0 and np.isnan(abf["specificity"])  # no absent frame when fused


def test_a_box_from_a_modality_that_marks_the_target_absent_scores_zero():
    ir = make_records([(GT, (GT, 0.9, 0.0, 0.05, 0.9)), (GT, None)])
    rgb = make_records([(None, (GT, 0.9, 0.0, 0.01, 0.9)), (None, (GT, 0.9, 0.0, 0.01, 0.9))])
    dbf = evaluate_records({"infrared": ir, "visible": rgb}, "dbf", theta_cls=0.5)
    # both frames pick RGB's box (lower σ̂², or the only one), but RGB marks the target absent: IoU 0
    assert dbf["miou"] == 0.0 and dbf["ap50"] == 0.0
    rgb_alone = evaluate_records({"infrared": ir, "visible": rgb}, "rgb", theta_cls=0.5)
    assert np.isnan(rgb_alone["miou"]) and rgb_alone["specificity"] == 0.0  # no RGB-present frame


def test_a_vacuous_frame_is_a_background_prediction_in_calibration():
    out = apply_method(Method("rgb"), pair_records(_protocol_case()))
    present = np.r_[np.ones(16, bool), np.zeros(4, bool)]
    c = belief_calibration(out, present)
    half = np.searchsorted(c.bin_edges, 0.5) - 1  # the (0.4, 0.5] bin holds the four vacuous frames
    assert c.bin_count[half] == 4 and c.bin_accuracy[half] == 1.0  # predicted absent, and absent


def test_evaluate_records_rejects_bad_input_clearly():
    records = _protocol_case()
    with pytest.raises(DatasetError, match="records\\['visible'\\].*lack columns"):
        evaluate_records({**records, "visible": records["visible"].drop(columns="u")}, "rgb", theta_cls=0.5)
    with pytest.raises(DatasetError, match="not a pandas DataFrame"):
        evaluate_records({"visible": [1, 2]}, "rgb", theta_cls=0.5)
    with pytest.raises(ConfigError, match="theta_cls"):
        evaluate_records(records, "rgb", theta_cls="auto")
    with pytest.raises(ConfigError, match="acc_variant"):
        evaluate_records(records, "rgb", theta_cls=0.5, acc_variant="vot")
    with pytest.raises(ConfigError, match="unknown method"):
        evaluate_records(records, "mean", theta_cls=0.5)


def test_evaluate_records_is_what_the_job_computes(splits):
    job = evaluate_method(splits, Method("dbf"), theta=0.3, acc_variant="edtc")
    for split, paired in splits.items():
        direct = evaluate_paired(paired, Method("dbf"), theta_cls=0.3, acc_variant="edtc")
        for name, value in direct.items():
            np.testing.assert_equal(job.metrics[f"{split}/{name}"], value)


def test_gate_activity_over_the_grid_and_at_theta():
    ir = make_records([(GT, (GT, 0.9, 0.0, 0.02, 0.9)), (GT, (GT, 0.5, 0.2, 0.02, 0.9))])
    metrics = evaluate_records({"infrared": ir}, "ir", theta_cls=0.35)
    # gate signals u = 0.1 and 0.3: below θ = 0.35, so inert at θ; 0.3 ≥ 0.05, so active over the grid
    assert metrics["gate_active"] == 0.0 and metrics["gate_active_grid"] == 1.0
    assert metrics["gate_max_signal"] == pytest.approx(0.3)


def test_conflict_per_situation():
    ir = make_records([(GT, (GT, 0.9, 0.0, 0.02, 0.9)), (GT, (GT, 0.6, 0.1, 0.02, 0.9)), (GT, None)])
    rgb = make_records([(GT, (GT, 0.2, 0.7, 0.02, 0.9)), (GT, None), (GT, None)])
    taxonomy = conflict_taxonomy(pair_records({"infrared": ir, "visible": rgb}))
    # C = Σ_{j≠k} b^rgb_j b^ir_k on frame 0: 0.2·0.0 + 0.7·0.9 = 0.63; one-detects frames: C = 0
    assert taxonomy["max_conflict_both"] == pytest.approx(0.63) and taxonomy["max_conflict"] == pytest.approx(
        0.63
    )
    assert taxonomy["max_conflict_one"] == 0.0 and taxonomy["max_conflict_neither"] == 0.0
    assert taxonomy["share_both"] == pytest.approx(1 / 3) and taxonomy["share_one"] == pytest.approx(1 / 3)


def test_size_bins_use_the_normalised_predicted_area_and_exclude_zero_iou():
    # frame 100 x 80 (make_records); predicted areas 100, 80, 60 ... px²; IoU > 0 except the last frame
    boxes = [(10.0, 10.0, 10.0, h) for h in (10.0, 8.0, 6.0, 4.0, 10.0, 9.0)] + [(60.0, 60.0, 10.0, 10.0)]
    sigma2 = [0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07]
    ir = make_records([(GT, (b, 0.9, 0.0, s, 0.9)) for b, s in zip(boxes, sigma2, strict=True)])
    table = size_stratified_sigma2(pair_records({"infrared": ir}), "infrared")
    assert table["frames"].sum() == 6  # the IoU = 0 frame is excluded
    # IoU = h / 10: success (≥ 0.5) for h ≥ 6 — failures are h = 4 only
    assert table["failures"].sum() == 1 and table["successes"].sum() == 5
    assert table.loc["small", "size_lo"] == pytest.approx(40 / 8000)  # area w·h / frame area
    assert table.loc["large", "size_hi"] == pytest.approx(100 / 8000)
    small = table.loc["small"]  # areas 40 and 60: the failure (σ̂² 0.04) and h = 6 (σ̂² 0.03)
    assert small["sigma2_failure"] == pytest.approx(0.04) and small["sigma2_success"] == pytest.approx(0.03)
    samples = sigma2_by_outcome(pair_records({"infrared": ir}), "infrared")
    assert samples["failure"].tolist() == [0.04] and len(samples["success"]) == 5


def test_attribute_breakdown_has_an_all_row(splits):
    attributes = {"TC": True, "FM": False, "SV": False, "LI": False, "LR": False, "OV": False, "OC": False}
    ir = make_records([(GT, (GT, 0.9, 0.0, 0.02, 0.9)), (GT, None)], "a").assign(**attributes, TC_tier="hard")
    ir = validate_records(ir, "hand-made")
    paired = pair_records({"infrared": ir})
    out = apply_method(Method("ir"), paired)
    table = attribute_breakdown(out, score_candidates(out, paired), paired, 0.5)
    assert list(table.index) == ["ALL", "TC", "TC:hard"] and table.loc["ALL", "sequences"] == 1
    assert table.loc["ALL", "acc"] == pytest.approx(table.loc["TC", "acc"])


def test_theta_is_calibrated_on_val_and_applied_unchanged_on_test():
    # val: Acc 1 for θ in 0.35..0.60 (largest tied: 0.60); test's own optimum would be 0.35..0.40
    val, test = theta_frames(0.62), theta_frames(0.42)
    ev = evaluate_method({"val": val, "test": test}, Method("ir"))
    assert ev.metrics["val/theta_cls"] == ev.metrics["test/theta_cls"] == pytest.approx(0.60)
    assert ev.metrics["val/acc"] == pytest.approx(1.0)
    assert ev.metrics["test/acc"] == pytest.approx(0.5)  # the FP at u = 0.42 < 0.60 is emitted
    on_test = evaluate_method({"val": test, "test": test}, Method("ir"))  # calibrated where it is scored
    assert on_test.metrics["test/theta_cls"] == pytest.approx(0.40) and on_test.metrics["test/acc"] == 1.0
    # the θ sweep on val: no frame emitted (miss, penalty 0.2), the TP only, then the TP and the FP
    curve = ev.tables["curves/theta_sweep_val"].set_index("theta")["acc"]
    expected = np.where(curve.index < 0.32, 0.5 - 0.2, np.where(curve.index < 0.62, 1.0, 0.5))
    np.testing.assert_allclose(curve.to_numpy(), expected)


def test_fps_adds_the_streams_and_the_fusion(splits):
    """A clock that advances 0.004 s per read: each split's fusion takes exactly 0.004 s (4 frames)."""
    seconds = {s: {"infrared": 0.01, "visible": 0.02} for s in splits}

    def fps(method):
        clock = itertools.count(0.0, 0.004).__next__
        return evaluate_method(splits, Method(method), stream_seconds=seconds, clock=clock).metrics["val/fps"]

    assert fps("ir") == pytest.approx(1 / (0.01 + 0.001), rel=1e-12)  # IR only, plus the fusion
    assert fps("dbf") == pytest.approx(1 / (0.01 + 0.02 + 0.001), rel=1e-12)  # both streams


def test_calibrated_thetas_are_the_jobs_theta_per_method_and_the_gated_one_reads_its_encodings_gate(splits):
    methods = [Method("ir"), Method("dbf", 0.5), Method("gated", encoding="objectness")]
    seen = []

    def gate(b_rgb, b_ir):
        seen.append(b_rgb.shape)
        return torch.full(b_rgb.shape[:-1], 0.5)

    thetas = calibrated_thetas(splits["val"], methods, {"objectness": gate}, "antiuav")
    assert list(thetas) == methods and len(seen) == 1
    for method in methods[:2]:
        job = evaluate_method(splits, method, acc_variant="antiuav")
        assert thetas[method] == job.metrics["val/theta_cls"]


def test_common_ground_truth_scores_a_single_stream_on_either_modality():
    # frame 1: only the visible camera sees the target, IR detects nothing there
    ir = make_records([(GT, (GT, 0.9, 0.0, 0.02, 0.9)), (None, None)], "c")
    rgb = make_records([(GT, (GT, 0.9, 0.0, 0.02, 0.9)), (GT, (GT, 0.9, 0.0, 0.02, 0.9))], "c")
    paired = pair_records({"infrared": ir, "visible": rgb})
    ev = evaluate_method({"val": paired, "test": paired}, Method("ir"), theta=0.5)
    # own labels: both IR frames right (a hit, a correct "absent"); common: frame 1 is a miss of 2 present
    assert ev.metrics["test/acc"] == pytest.approx(1.0)
    assert ev.metrics["test/common_acc"] == pytest.approx(1 / 2 - 0.2 * (1 / 2) ** 0.3)
    assert ev.metrics["test/common_miou"] == pytest.approx(0.5) and ev.metrics["test/miou"] == pytest.approx(
        1.0
    )
    table = ev.tables["tables/per_sequence_test"]
    assert table[["present", "common_present"]].iloc[0].tolist() == [1, 2]
    fused = evaluate_method({"val": paired, "test": paired}, Method("abf"), theta=0.5)
    for name in ("acc", "ap50", "miou"):  # a fused method's own rule is the common one
        assert fused.metrics[f"test/common_{name}"] == fused.metrics[f"test/{name}"]
