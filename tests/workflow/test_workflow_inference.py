"""Inference records of a (hand-initialised) evidential detector on the tiny split."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from detector_factory import ANCHORS, confident_model, stored_weights
from split_factory import SIZES, write_tiny_split

from uavfuse.data import AntiUAVDataset
from uavfuse.data.letterbox import scale_boxes_to_original
from uavfuse.data.stream import iter_split_batches, normalise_images
from uavfuse.detector import YOLOv5
from uavfuse.detector.postprocess import select_detection
from uavfuse.errors import ConfigError
from uavfuse.records.schema import read_records
from uavfuse.workflow import inference as infer
from uavfuse.workflow.artifacts import ArtifactStore
from uavfuse.workflow.inference import infer_stream


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("infer")
    root = write_tiny_split(tmp / "data")
    store = ArtifactStore(tmp / "artifacts")
    model = confident_model()
    weights = stored_weights(store, "evidential", model, "confident")
    plain = stored_weights(store, "baseline", YOLOv5.variant("tiny", levels=(3, 4), anchors=ANCHORS), "plain")
    cfg = {
        "data": {"root": str(root), "img_size": [64, 64], "num_workers": 0, "cache_dir": None},
        "model": {"conf_thres": 0.25},
        "trainer": {"infer_batch_size": 5, "progress_bar": False},
    }
    return {"root": root, "store": store, "weights": weights, "plain": plain, "cfg": cfg, "model": model}


def test_records_match_the_detector_frame_by_frame(setup):
    art = infer_stream(setup["cfg"], "visible", "train", setup["weights"], setup["store"])
    rec = read_records(art.path)
    dataset = AntiUAVDataset(setup["root"], "train")
    assert len(rec) == 32 and art.meta["result"]["frames"] == 32
    assert rec["sequence"].tolist() == ["seq_a"] * 16 + ["seq_b"] * 16
    assert rec["frame"].tolist() == list(range(16)) * 2
    assert (rec["frame_w"] == SIZES["visible"][0]).all() and (rec["frame_h"] == SIZES["visible"][1]).all()
    labels = np.concatenate([dataset[name].track("visible").boxes for name in ("seq_a", "seq_b")])
    np.testing.assert_array_equal(rec[["gt_x", "gt_y", "gt_w", "gt_h"]].to_numpy(), labels)
    assert rec["gt_exist"].tolist() == [t % 5 != 4 for t in range(16)] * 2

    # the same frames through the detector directly, channels-last as inference runs it (the random
    # net has near-tied candidates, which another memory format's rounding may order differently)
    model = setup["model"].to(memory_format=torch.channels_last)
    parts = []
    with torch.inference_mode():
        for batch in iter_split_batches(dataset, "visible", img_size=(64, 64), batch_size=32):
            meta = batch["meta"]
            images = normalise_images(batch["images"]).contiguous(memory_format=torch.channels_last)
            parts.append((select_detection(model(images), model, conf_thres=0.25), meta))
    frames, meta = parts[0]
    assert frames.detected.all() and rec["detected"].all()
    center = scale_boxes_to_original(frames.box_xywh.double(), meta["ratio"], meta["pad"], fmt="xywh").numpy()
    topleft = np.concatenate([center[:, :2] - center[:, 2:] / 2, center[:, 2:]], axis=1)
    inside = (topleft[:, :2] >= 0).all(1) & (topleft[:, :2] + topleft[:, 2:] <= [80, 60]).all(1)
    assert inside.any()
    np.testing.assert_allclose(
        rec[["box_x", "box_y", "box_w", "box_h"]].to_numpy()[inside], topleft[inside], atol=1e-4
    )
    box = rec[["box_x", "box_y", "box_w", "box_h"]].to_numpy()
    assert (box[:, :2] >= 0).all() and (box[:, :2] + box[:, 2:] <= np.array([80, 60]) + 1e-9).all()
    np.testing.assert_allclose(rec["b_uav"], frames.belief[:, 0].numpy(), rtol=1e-6)
    np.testing.assert_allclose(rec["u"], frames.uncertainty.numpy(), rtol=1e-6)
    np.testing.assert_allclose(rec["sigma2"], frames.sigma2.numpy(), rtol=1e-6)
    np.testing.assert_allclose(rec["confidence"], rec["objectness"] * rec["b_uav"], rtol=1e-5)
    ratio = meta["ratio"][0]
    np.testing.assert_allclose(rec["var_x"], frames.var_xywh[:, 0].numpy() / ratio[0] ** 2, rtol=1e-5)
    # train sequences have sidecar attributes
    assert rec["TC"].tolist() == [True] * 16 + [False] * 16 and rec["TC_tier"].iloc[0] == "mid"


def test_no_detection_gives_vacuous_rows_and_na_attributes(setup):
    cfg = {**setup["cfg"], "model": {"conf_thres": 0.9999}}
    rec = read_records(infer_stream(cfg, "infrared", "val", setup["weights"], setup["store"]).path)
    assert len(rec) == 8 and not rec["detected"].any()
    assert rec[["box_x", "var_x", "objectness", "confidence"]].isna().all().all()
    assert (rec["u"] == 1).all() and (rec["b_uav"] == 0).all() and np.isinf(rec["sigma2"]).all()
    assert rec["TC"].isna().all() and rec["TC_tier"].isna().all()
    assert (rec["frame_w"] == SIZES["infrared"][0]).all()


def test_records_are_reused_and_keyed_by_split_and_threshold(setup, monkeypatch):
    first = infer_stream(setup["cfg"], "visible", "train", setup["weights"], setup["store"])
    monkeypatch.setattr(infer, "predict_views", lambda *a, **k: pytest.fail("rebuilt an existing artifact"))
    assert infer_stream(setup["cfg"], "visible", "train", setup["weights"], setup["store"]).key == first.key
    monkeypatch.undo()
    val = infer_stream(setup["cfg"], "visible", "val", setup["weights"], setup["store"])
    assert val.key != first.key and val.meta["upstream"] == {"weights": setup["weights"].key}
    assert isinstance(read_records(val.path), pd.DataFrame)


def test_records_need_both_heads(setup):
    with pytest.raises(ConfigError, match="Gaussian and evidential heads"):
        infer_stream(setup["cfg"], "visible", "val", setup["plain"], setup["store"])
