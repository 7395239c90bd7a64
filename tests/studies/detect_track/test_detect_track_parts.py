"""The detect-track study's calibration, metrics and report on hand-made frames and rows."""

import math

import numpy as np
import pandas as pd
import pytest

from uavfuse.evaluation.scoring import Scored
from uavfuse.evaluation.statistics import StatsConfig
from uavfuse.fusion.methods import Method, MethodOutput
from uavfuse.records.paired import PairedFrames, StreamFrames
from uavfuse.studies.detect_track.differences import COLUMNS, SEQUENCE_COLUMNS, differences, sequence_rows
from uavfuse.studies.detect_track.evaluate import (
    REPORTED,
    RunFrames,
    calibrated_thresholds,
    detect_gated,
    permissive,
    run_metrics,
)
from uavfuse.studies.detect_track.report import (
    calibration_section,
    conclusion,
    detect_track_table,
    findings,
    tidy_rows,
)
from uavfuse.switching.switcher import Thresholds


def _paired(n: int, sequences: np.ndarray) -> PairedFrames:
    gt = np.tile([10.0, 10.0, 10.0, 10.0], (n, 1))
    stream = StreamFrames(
        gt_exist=np.ones(n, bool),
        gt_box=gt,
        detected=np.ones(n, bool),
        box=gt.copy(),
        objectness=np.ones(n),
        belief=np.tile([0.9, 0.0], (n, 1)),
        uncertainty=np.full(n, 0.1),
        sigma2=np.full(n, 0.1),
        frame_area=np.full(n, 1e4),
    )
    frames = np.concatenate([np.arange((sequences == k).sum()) for k in np.unique(sequences)])
    return PairedFrames(("a", "b"), sequences, frames, {"infrared": stream}, None)


def _frames(track, reported, u, sigma2, iou_ok, signal=None):
    n = len(track)
    box = np.where(np.asarray(iou_ok)[:, None], [10.0, 10.0, 10.0, 10.0], [50.0, 50.0, 5.0, 5.0])
    out = MethodOutput(
        method="ir",
        modalities=("infrared",),
        belief=np.tile([0.9, 0.0], (n, 1)),
        uncertainty=np.asarray(u, float),
        gate_signal=np.where(reported, 0.0, 1.0),
        score=np.ones(n),
        source=np.zeros(n, dtype=np.int64),
        box=box,
        sigma2=np.asarray(sigma2, float),
    )
    ok = np.asarray(iou_ok)
    signal = np.asarray(u if signal is None else signal, float)  # u: an uncertainty-gated method's signal
    return RunFrames(np.asarray(track), out, Scored(np.ones(n, bool), ok, np.where(ok, 1.0, 0.0)), signal)


def test_thresholds_are_the_95th_percentiles_of_successful_starts_and_maintained_frames():
    # frames: 0–3 started tracking (DETECT, reported), 4–8 tracked; frame 3 and 8 missed the target
    track = [False] * 4 + [True] * 5
    reported = [True] * 9
    u = [0.1, 0.2, 0.3, 0.9, 0.2, 0.4, 0.6, 0.8, 0.05]
    sigma2 = [1.0, 2.0, 3.0, 9.0, 0.5, 0.6, 0.7, 0.8, 5.0]
    ok = [True, True, True, False, True, True, True, True, False]
    got = calibrated_thresholds(_frames(track, reported, u, sigma2, ok), permissive(0.5))
    assert got.cls_det == pytest.approx(np.percentile([0.1, 0.2, 0.3], 95))
    assert got.loc_det == pytest.approx(np.percentile([1.0, 2.0, 3.0], 95))
    assert got.cls_trk == pytest.approx(np.percentile([0.2, 0.4, 0.6, 0.8], 95))
    assert got.loc_trk == pytest.approx(np.percentile([0.5, 0.6, 0.7, 0.8], 95))
    # no successful frame in a group: that threshold keeps the pass's permissive value
    none = calibrated_thresholds(
        _frames([False, False], [True, True], [0.1, 0.2], [1, 2], [False, False]), permissive(0.5)
    )
    assert none == Thresholds(0.5, math.inf, permissive(0.5).cls_trk, math.inf)


def test_naive_thresholds_are_percentiles_of_its_own_gate_signal():
    # a naive run: its switch compared 1 − b_fused(uav) with θ_cls, so that is what calibration reads, not u
    track, reported, ok = [False, False, True, True], [True] * 4, [True] * 4
    u, one_minus_b = [0.01, 0.02, 0.03, 0.04], [0.3, 0.4, 0.5, 0.6]
    got = calibrated_thresholds(_frames(track, reported, u, [1.0] * 4, ok, one_minus_b), permissive(0.5))
    assert got.cls_det == pytest.approx(np.percentile([0.3, 0.4], 95))
    assert got.cls_trk == pytest.approx(np.percentile([0.5, 0.6], 95))


def test_track_share_and_switches_count_within_sequences_only():
    sequences = np.array([0, 0, 0, 0, 1, 1])
    track = [False, True, True, False, True, True]  # a: 2 switches; b starts in TRACK: no switch across
    frames = _frames(track, [True] * 6, [0.1] * 6, [0.1] * 6, [True] * 6)
    metrics = run_metrics(frames, _paired(6, sequences), "antiuav")
    assert metrics["track_share"] == pytest.approx(4 / 6)
    assert metrics["switches_per_100"] == pytest.approx(100 * 2 / 6)
    assert metrics["acc"] == pytest.approx(1.0) and metrics["miou"] == pytest.approx(1.0)


def _rows():
    rows = []
    for seed, gains in ((0, (0.02, 0.01)), (1, (0.03, 0.012))):
        for data, base in (("default", 0.8), ("reappearance", 0.5)):
            verify_gain, peak_gain = gains if data == "reappearance" else (0.0, 0.0)
            for config, acc in (
                ("detect", base),
                ("detect_track_peak", base + peak_gain),
                ("detect_track_verify", base + verify_gain),
            ):
                rows.append(
                    {"seed": seed, "configuration": config, "data": data, "method": "dbf", "split": "test",
                     "metric": "acc", "value": acc}
                )  # fmt: skip
    return pd.DataFrame(rows)


def test_tidy_rows_and_table():
    tidy = tidy_rows(_rows())
    assert list(tidy.columns) == ["configuration", "data", "method", "split", "metric", "mean", "std", "n"]
    cell = tidy[(tidy.configuration == "detect_track_verify") & (tidy.data == "reappearance")].iloc[0]
    assert cell["mean"] == pytest.approx(0.525) and cell["std"] == pytest.approx(np.std([0.52, 0.53], ddof=1))
    table = detect_track_table(tidy)
    assert table.key == "detect_track" and [b.title for b in table.blocks] == [
        "data: default",
        "data: reappearance",
    ]


STATS = StatsConfig(replicates=1000)


def _per_sequence(verify_gain: float, peak_gain: float, gates_gain: float | None = None) -> pd.DataFrame:
    """3 seeds × 20 sequences per data set; the gains apply on reappearance only, every cell alike;
    ``gates_gain``: the detect_gates arms' gain (None: no such arms)."""
    rng = np.random.default_rng(0)
    rows = []
    for data in ("default", "reappearance"):
        base = rng.uniform(0.4, 0.8, (3, 20))
        gains = {"detect": 0.0, "detect_track_peak": peak_gain, "detect_track_verify": verify_gain}
        if gates_gain is not None:
            gains |= {"detect_gates_peak": gates_gain, "detect_gates_verify": gates_gain}
        for config, gain in gains.items():
            shift = gain if data == "reappearance" else 0.0
            for seed in range(3):
                acc = base[seed] + shift + rng.normal(0, 0.002, 20)
                rows += sequence_rows(acc, [f"{data}{i}" for i in range(20)], seed, data, config, "dbf")
    return pd.DataFrame(rows, columns=SEQUENCE_COLUMNS)


def test_contrasts_and_findings_from_per_sequence_acc():
    table, families = differences(_per_sequence(0.05, 0.0), ["dbf"], STATS)
    assert list(table.columns) == COLUMNS
    assert families["detect-track vs detect"].m == 4 and families["reappearance vs default"].m == 2
    row = table[(table.family == "verify vs peak") & (table.data == "reappearance")].iloc[0]
    assert row["verdict"] == "better" and row["mean"] == pytest.approx(0.05, abs=2e-3)
    gain = table[(table.family == "reappearance vs default") & (table.configuration == "detect_track_verify")]
    assert gain.verdict.iloc[0] == "better" and gain.n_sequences.iloc[0] == 20
    peak = table[(table.family == "reappearance vs default") & (table.configuration == "detect_track_peak")]
    assert peak.verdict.iloc[0] == "equivalent"
    text = findings(table, families, STATS, {"seeds": "0, 1, 2"})
    assert "- reappearance, DBF: verify − peak = +0.05" in text and "], better, q = " in text
    assert "- DBF, detect_track_verify: gain over detect on reappearance − on default = +0.05" in text
    assert "Both explanations have support" in text
    assert "Holm-adjusted over the m = 2" in text


def test_tracking_and_gating_effects_are_separate_contrasts():
    table, families = differences(_per_sequence(0.05, 0.0, gates_gain=0.03), ["dbf"], STATS)
    rows = table[table.data == "reappearance"].set_index("comparison")
    tracking = rows.loc["detect_track_verify − detect_gates_verify", "mean"]
    gating = rows.loc["detect_gates_verify − detect", "mean"]
    assert tracking == pytest.approx(0.02, abs=2e-3) and gating == pytest.approx(0.03, abs=2e-3)
    assert tracking + gating == pytest.approx(rows.loc["detect_track_verify − detect", "mean"])
    assert families["tracking effect"].m == 4 and families["gating effect"].m == 4
    text = findings(table, families, STATS, {})
    assert "## Tracking itself" in text and "## The gates alone" in text


def test_detect_gated_reports_only_frames_within_both_detect_branch_thresholds():
    paired = _paired(3, np.array([0, 0, 0]))  # every frame: u 0.1, σ̂² 0.1, b(uav) 0.9
    loose = detect_gated(paired, Method("ir"), Thresholds(0.5, 0.2, 0.5, 0.2))
    tight_loc = detect_gated(paired, Method("ir"), Thresholds(0.5, 0.05, 0.5, 0.2))
    tight_cls = detect_gated(paired, Method("ir"), Thresholds(0.1, 0.2, 0.5, 0.2))  # u < 0.1 fails
    assert loose.emitted(REPORTED).all() and not tight_loc.emitted(REPORTED).any()
    assert not tight_cls.emitted(REPORTED).any()


def _verdicts(*verdicts: str) -> pd.DataFrame:
    return pd.DataFrame({"verdict": list(verdicts)})


@pytest.mark.parametrize(
    ("e1", "e2", "expected"),
    [
        (("better", "inconclusive"), ("equivalent",), "Only explanation 1 has support"),
        (("worse",), ("better",), "Only explanation 2 has support"),
        (("better",), ("better", "worse"), "Both explanations have support"),
        (("equivalent",), ("equivalent", "equivalent"), "every contrast of both is equivalent"),
        (
            ("inconclusive", "worse"),
            ("equivalent",),
            "no contrast is *better* (0 better, 1 equivalent, 1 inconclusive, 1 worse of 3 contrasts)",
        ),
        ((), ("better",), "at least one is not"),
    ],
)
def test_conclusion_states_only_what_the_verdicts_show(e1, e2, expected):
    assert expected in conclusion(_verdicts(*e1), _verdicts(*e2))


def test_unmeasured_sections_say_so():
    table, families = differences(_per_sequence(0.0, 0.0).query("data == 'default'"), ["dbf"], STATS)
    text = findings(table, families, STATS, {})
    assert "- Explanation 2: not measured (needs both data sets" in text
    assert "changes Acc too little" not in text and "favour" not in text


def test_calibration_support_flags_thresholds_from_fewer_than_30_started_tracks():
    thresholds = pd.DataFrame(
        [
            {
                "seed": s,
                "data": d,
                "method": m,
                "configuration": "detect_track_peak",
                "n_started": n,
                "n_maintained": 5 * n,
            }
            for s in (0, 1)
            for d, n in (("default", 12 + s), ("reappearance", 45 + s))
            for m in ("ir", "dbf")
        ]
    )
    lines = calibration_section(thresholds)
    assert lines[0] == "## Calibration support (val frames behind each threshold)"
    assert (
        "- default: started tracks 12–13, maintained frames 60–65; below 30 started in 4 of 4 (seed, "
        "configuration, method) cells (detect_track_peak/DBF, detect_track_peak/IR)." in lines
    )
    assert (
        "- reappearance: started tracks 45–46, maintained frames 225–230; at least 30 started in every cell."
        in lines
    )
    text = findings(*differences(_per_sequence(0.0, 0.0), ["dbf"], STATS), STATS, {}, thresholds)
    assert "## Calibration support" in text and calibration_section(pd.DataFrame()) == []
