"""The efficiency benchmark: params / GFLOPs bookkeeping, timing summaries, the stages it times being
``detect``'s frame → decision code, an end-to-end run on a tiny mp4 dataset and its MLflow run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
from detector_factory import varied_model
from mlflow.tracking import MlflowClient

from uavfuse.bench import (
    MODES,
    STAGES,
    TABLE_COLUMNS,
    cycle_batches,
    describe_hw,
    dual_stream_ratios,
    measure_models,
    open_sources,
    run_bench,
    summarise_timings,
    time_iteration,
)
from uavfuse.data import AntiUAVDataset
from uavfuse.detector import YOLOv5, count_parameters, flops
from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evidential import GateMLP
from uavfuse.fusion.methods import METHODS, Method, required_modalities
from uavfuse.streaming.pipeline import Rule, StreamingDetector
from uavfuse.workflow.mlflow_runs import ensure_experiment, log_bench, start_run

SIZES = {"infrared": (80, 64), "visible": (96, 64)}  # (W, H) of the tiny videos
FRAMES = 4
IMG_SIZE = {"infrared": [64, 96], "visible": [64, 96]}


def write_mp4_split(root: Path, split: str = "test") -> Path:
    """Two sequences (seq_a, seq_b) of FRAMES random frames per modality as mp4v videos with labels."""
    rng = np.random.default_rng(0)
    for name in ("seq_a", "seq_b"):
        folder = root / split / name
        folder.mkdir(parents=True)
        for modality, (w, h) in SIZES.items():
            writer = cv2.VideoWriter(
                str(folder / f"{modality}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25, (w, h)
            )
            for _ in range(FRAMES):
                writer.write(rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
            writer.release()
            labels = {"exist": [1] * FRAMES, "gt_rect": [[5, 5, 8, 8]] * FRAMES}
            (folder / f"{modality}.json").write_text(json.dumps(labels))
    return root


def detector(seed: int, levels=(3, 4), heads: bool = True) -> YOLOv5:
    torch.manual_seed(seed)
    return YOLOv5.variant("tiny", levels=levels, gaussian=heads, evidential=heads)


# --- params and GFLOPs --------------------------------------------------------------------------------------
def test_measure_models_sums_the_streams_and_adds_the_gate():
    models = {"infrared": detector(0, levels=(3, 4)), "visible": detector(1, levels=(3, 4, 5))}
    hw = {"infrared": (64, 96), "visible": (96, 96)}
    gate = GateMLP()
    table = measure_models(models, hw, gate=gate)
    assert list(table.index) == list(METHODS)
    p_ir, p_rgb = count_parameters(models["infrared"]), count_parameters(models["visible"])
    g_ir, g_rgb = flops(models["infrared"], hw["infrared"]), flops(models["visible"], hw["visible"])
    assert p_ir != p_rgb and g_ir > 0 and g_rgb > 0
    assert table.at["ir", "params"] == p_ir and table.at["rgb", "params"] == p_rgb
    assert table.at["ir", "gflops"] == g_ir and table.at["rgb", "gflops"] == g_rgb
    for method in ("naive", "abf", "dbf", "dbf_doc", "dms"):
        assert table.at[method, "params"] == p_ir + p_rgb
        assert table.at[method, "gflops"] == pytest.approx(g_ir + g_rgb, rel=1e-12)
    # gate 4 -> 16 -> 1: 97 parameters, 2 * (4 * 16 + 16 * 1) = 160 FLOPs per frame
    assert count_parameters(gate) == 97
    assert table.at["gated", "params"] == p_ir + p_rgb + 97
    assert table.at["gated", "gflops"] == pytest.approx(g_ir + g_rgb + 160e-9, rel=1e-12)
    assert table.at["ir", "input_hw"] == "IR 64x96" and table.at["rgb", "input_hw"] == "RGB 96x96"
    assert table.at["dbf", "input_hw"] == "IR 64x96, RGB 96x96"


def test_measure_models_needs_both_streams_for_fused_methods():
    with pytest.raises(ConfigError, match="visible"):
        measure_models({"infrared": detector(0)}, {"infrared": (64, 64)}, methods=["ir", "abf"])
    table = measure_models({"infrared": detector(0)}, {"infrared": (64, 64)}, methods=["ir"])
    assert list(table.index) == ["ir"]


def test_describe_hw_puts_ir_first():
    assert describe_hw({"visible": (640, 640), "infrared": (512, 640)}) == "IR 512x640, RGB 640x640"


# --- timing summaries (hand-computed) -----------------------------------------------------------------------
def test_summarise_timings_by_hand():
    seconds = np.array([[1, 0, 2, 0, 1], [2, 1, 3, 1, 1], [1, 1, 1, 1, 0]], dtype=float)  # totals 4, 8, 4
    row = summarise_timings({"ir": seconds}, frames_per_iteration=2).loc["ir"]
    assert row["fps"] == 0.5  # 2 frames / median 4 s
    assert row["ms_per_frame"] == 2000.0
    assert row["fusion_share"] == 0.25  # median fusion 1 s / median total 4 s
    assert [row[f"ms_{s}"] for s in STAGES] == [500.0, 500.0, 1000.0, 500.0, 500.0]
    with pytest.raises(ValueError, match="repeats"):
        summarise_timings({"ir": np.zeros((2, 3))}, 1)


def test_dual_stream_ratios_by_hand():
    ratio_sum, ratio_max = dual_stream_ratios({"ir": 2.0, "rgb": 3.0, "abf": 5.5, "dbf": 4.5})
    assert ratio_sum == 1.0 and ratio_max == pytest.approx(5 / 3)
    assert all(math.isnan(v) for v in dual_stream_ratios({"ir": 2.0, "abf": 4.0}))
    assert all(math.isnan(v) for v in dual_stream_ratios({"ir": 2.0, "rgb": 3.0}))


# --- end to end on a tiny mp4 dataset ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def data_root(tmp_path_factory) -> Path:
    return write_mp4_split(tmp_path_factory.mktemp("bench") / "data")


# --- the stages timed are detect's frame → decision code ---------------------------------------------------
MODALITIES = ("visible", "infrared")
OUTPUT_ARRAYS = ("belief", "uncertainty", "gate_signal", "score", "source", "box", "sigma2")


@pytest.fixture(scope="module")
def streaming():
    """detect's detector: a network per stream whose opinions vary from frame to frame."""
    models = {m: varied_model() for m in MODALITIES}
    return StreamingDetector(
        models, {m: tuple(IMG_SIZE[m]) for m in MODALITIES}, conf_thres=0.25, device=torch.device("cpu")
    )


def test_cycle_batches_reads_full_batches_of_the_sequences_in_turn(data_root, streaming):
    dataset = AntiUAVDataset(data_root, "test")
    sources = open_sources(dataset, MODALITIES)
    batches = cycle_batches(streaming, sources, ("infrared",), 3)  # 4 frames a sequence: one full batch
    got = [next(batches) for _ in range(3)]
    batches.close()
    assert [name for name, _ in got] == ["seq_a", "seq_b", "seq_a"]
    expected = list(dataset["seq_b"].frames("infrared", 0, 3))
    for _, batch in got:
        assert batch.frames.tolist() == [0, 1, 2] and set(batch.images) == {"infrared"}
        assert batch.images["infrared"].shape == (3, 3, *IMG_SIZE["infrared"])
    for frame, want in zip(got[1][1].originals["infrared"], expected, strict=True):
        np.testing.assert_array_equal(frame, want)
    with pytest.raises(DatasetError, match="no sequence has 5 paired frames"):
        next(cycle_batches(streaming, sources, MODALITIES, 5))


@pytest.mark.parametrize("method", ["dbf", "ir", "gated"])
def test_the_bench_stages_decide_what_detect_decides_on_the_same_frames(data_root, streaming, method):
    sources = open_sources(AntiUAVDataset(data_root, "test"), MODALITIES)
    torch.manual_seed(0)
    rule = Rule(Method(method, 0.5, "objectness"), 0.5, gate=GateMLP().eval())
    signal = np.concatenate([d.out.gate_signal for s in sources for d in streaming.decide(s, rule, 2)])
    rule = Rule(rule.method, float(np.median(signal)), gate=rule.gate)
    detected = [d for s in sources for d in streaming.decide(s, rule, 2)]  # detect's loop, both streams read
    streams = required_modalities(method, MODALITIES)
    batches = cycle_batches(streaming, sources, streams, 2)
    with torch.inference_mode():
        timed = [time_iteration(streaming, batches, rule) for _ in range(len(detected) + 1)]
    batches.close()
    for (laps, got), want in zip(timed, [*detected, detected[0]], strict=True):
        assert laps.shape == (len(STAGES),) and set(got.paired.streams) == set(streams)
        np.testing.assert_array_equal(got.paired.frame, want.paired.frame)
        assert got.out.modalities == want.out.modalities
        for name in OUTPUT_ARRAYS:
            np.testing.assert_array_equal(getattr(got.out, name), getattr(want.out, name))
        np.testing.assert_array_equal(got.emitted, want.emitted)
    emitted = np.concatenate([d.emitted for d in detected])
    assert emitted.any() and not emitted.all()


@pytest.fixture(scope="module")
def bench(data_root):
    infrared = detector(0)
    threads = torch.get_num_threads()
    result = run_bench(
        {"infrared": infrared, "visible": detector(1)},
        data_root,
        split="test",
        img_size=IMG_SIZE,
        batch_size=2,
        warmup=1,
        repeats=2,
        threads=1,
    )
    return {"result": result, "infrared": infrared, "threads": threads}


def test_run_bench_gives_finite_positive_numbers_for_every_method(bench):
    result = bench["result"]
    table = result.table
    assert list(table.index) == list(METHODS) and list(table.columns) == list(TABLE_COLUMNS)
    for column in ("fps_latency", "fps_throughput", "ms_latency", "ms_throughput", "gflops"):
        values = table[column].to_numpy(float)
        assert np.isfinite(values).all() and (values > 0).all(), column
    shares = table[[f"fusion_share_{m}" for m in MODES]].to_numpy(float)
    assert ((shares >= 0) & (shares <= 1)).all()
    assert 0 <= result.fusion_time_share <= 1
    assert result.fusion_time_share == shares[2:].max()  # fused methods only, both modes
    # two forwards cost about twice one: dual / (IR + RGB) near 1; both ratios from the run's own times
    assert 0.25 < result.dual_single_ratio < 4
    ms = table["ms_latency"]
    dual = ms.drop(["ir", "rgb"]).mean()
    assert result.dual_single_ratio == pytest.approx(dual / (ms["ir"] + ms["rgb"]))
    assert result.dual_slowest_ratio == pytest.approx(dual / max(ms["ir"], ms["rgb"]))
    np.testing.assert_allclose(table["fps_latency"], 1e3 / table["ms_latency"])
    assert len(result.stages) == len(METHODS) * len(MODES) * len(STAGES)
    assert (result.stages["ms_per_frame"] >= 0).all()
    assert result.device == "cpu" and result.input_hw == "IR 64x96, RGB 64x96"
    assert result.settings["threads"] == 1 and result.settings["batch_size"] == 2
    assert table.at["ir", "params"] == count_parameters(bench["infrared"])
    # the caller's model was copied, not moved or switched to eval; torch's thread count is restored
    assert bench["infrared"].training and torch.get_num_threads() == bench["threads"]


def test_run_bench_rejects_bad_input(data_root):
    models = {"infrared": detector(0), "visible": detector(1)}
    kwargs = {"img_size": IMG_SIZE, "warmup": 0, "repeats": 1}
    with pytest.raises(ConfigError, match="heads"):
        run_bench({**models, "visible": detector(1, heads=False)}, data_root, **kwargs)
    with pytest.raises(ConfigError, match="visible"):
        run_bench({"infrared": models["infrared"]}, data_root, methods=["ir", "dbf"], **kwargs)
    with pytest.raises(ConfigError, match="unknown method"):
        run_bench(models, data_root, methods=["mean"], **kwargs)
    with pytest.raises(ConfigError, match="batch_size"):
        run_bench(models, data_root, batch_size=0, **kwargs)
    with pytest.raises(ConfigError, match="multiples of 32"):
        run_bench(models, data_root, img_size={"infrared": [60, 96]}, methods=["ir"], warmup=0, repeats=1)


def test_log_bench_writes_the_run(bench, tmp_path):
    result = bench["result"]
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    experiment = ensure_experiment(uri, "bench-test", artifact_location=tmp_path / "mlruns")
    parent = start_run(uri, experiment, "sweep", {"kind": "sweep"})
    run_id = log_bench(result, uri, experiment, parent_run_id=parent, tags={"seed": 0})
    client = MlflowClient(uri)
    run = client.get_run(run_id)
    tags, metrics = run.data.tags, run.data.metrics
    assert run.info.status == "FINISHED"
    assert tags["kind"] == "bench" and tags["device"] == "cpu" and tags["seed"] == "0"
    assert tags["input_hw"] == "IR 64x96, RGB 64x96" and tags["mlflow.parentRunId"] == parent
    for method in METHODS:
        for column in ("params", "gflops", "fps_latency", "fps_throughput"):
            assert metrics[f"{method}/{column}"] == pytest.approx(float(result.table.at[method, column]))
    assert metrics["dual_single_ratio"] == pytest.approx(result.dual_single_ratio)
    assert metrics["fusion_time_share"] == pytest.approx(result.fusion_time_share)
    assert run.data.params["batch_size"] == "2"
    files = {f.path for f in client.list_artifacts(run_id, "tables")}
    assert files == {"tables/efficiency.csv", "tables/bench_stages.csv"}
    path = client.download_artifacts(run_id, "tables/efficiency.csv", str(tmp_path / "dl"))
    table = pd.read_csv(path, index_col="method")
    assert list(table.index) == list(METHODS)
    assert (table["params"] == result.table["params"]).all()
