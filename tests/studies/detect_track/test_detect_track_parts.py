"""The detect-track study's calibration, metrics and report on hand-made frames and rows."""

import math

import numpy as np
import pandas as pd
import pytest

from uavfuse.evaluation.scoring import Scored
from uavfuse.fusion.methods import MethodOutput
from uavfuse.records.paired import PairedFrames, StreamFrames
from uavfuse.studies.detect_track.evaluate import RunFrames, calibrated_thresholds, permissive, run_metrics
from uavfuse.studies.detect_track.report import detect_track_table, findings, tidy_rows, verdict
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


def _frames(track, reported, u, sigma2, iou_ok):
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
    return RunFrames(np.asarray(track), out, Scored(np.ones(n, bool), ok, np.where(ok, 1.0, 0.0)))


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
                    {
                        "seed": seed,
                        "configuration": config,
                        "data": data,
                        "method": "dbf",
                        "split": "test",
                        "metric": "acc",
                        "value": acc,
                    }
                )
    return pd.DataFrame(rows)


def test_tidy_rows_verdicts_and_findings():
    rows = _rows()
    tidy = tidy_rows(rows)
    assert list(tidy.columns) == ["configuration", "data", "method", "split", "metric", "mean", "std", "n"]
    cell = tidy[(tidy.configuration == "detect_track_verify") & (tidy.data == "reappearance")].iloc[0]
    assert (
        cell["mean"] == pytest.approx(0.525)
        and cell["std"] == pytest.approx(np.std([0.52, 0.53], ddof=1))
        and cell["n"] == 2
    )
    assert verdict(np.array([0.01, 0.02])) == "higher" and verdict(np.array([0.01, -0.02])) == "no difference"
    assert verdict(np.array([-0.01, -0.006])) == "lower" and verdict(np.array([])) == "not measured"
    text = findings(rows, {"seeds": "0, 1"}, ["dbf"])
    assert "reappearance, DBF: verify − peak: +0.014" in text
    assert "DBF, detect_track_peak: gain over detect on reappearance − on default: +0.011" in text
    assert "Both explanations find support." in text
    table = detect_track_table(tidy)
    assert table.key == "detect_track" and [b.title for b in table.blocks] == [
        "data: default",
        "data: reappearance",
    ]
