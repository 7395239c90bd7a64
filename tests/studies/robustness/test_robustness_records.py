"""Corrupted streams' records: severity 0 and other modalities' corruptions are the clean records bit for
bit, lost frames are no-detection records (so C = 0 there under the vacuous encoding), and a
single-modality corruption leaves the other stream's metrics exactly unchanged."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
from detector_factory import confident_model, stored_weights
from split_factory import write_tiny_split

from uavfuse.data import AntiUAVDataset
from uavfuse.data.dataset import Sequence
from uavfuse.degrade import LOST, Degradation, frame_maps
from uavfuse.evaluation import evaluate_records
from uavfuse.fusion.methods import stream_conflict
from uavfuse.records.inference import predict_split, predict_views
from uavfuse.records.schema import read_records, validate_records
from uavfuse.studies.robustness.conditions import Condition
from uavfuse.studies.robustness.records import paired_views
from uavfuse.workflow.artifacts import ArtifactStore
from uavfuse.workflow.inference import infer_stream, infer_views, records_config
from uavfuse.workflow.settings import parse_settings

IMG = (64, 64)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robust")
    root = write_tiny_split(tmp / "data")
    store = ArtifactStore(tmp / "artifacts")
    model = confident_model()
    weights = stored_weights(store, "evidential", model, "confident")
    cfg = {
        "data": {"root": str(root), "img_size": list(IMG), "num_workers": 0, "cache_dir": None},
        "model": {"conf_thres": 0.25},
        "trainer": {"infer_batch_size": 3, "progress_bar": False},
    }
    return {"root": root, "store": store, "weights": weights, "cfg": cfg, "model": model}


def records(setup, modality, split="train", degradation=None, **kw):
    art = infer_stream(
        setup["cfg"], modality, split, setup["weights"], setup["store"], degradation=degradation, **kw
    )
    return art, read_records(art.path)


SETTINGS = {"img_size": IMG, "frame_stride": 1, "batch_size": 4, "conf_thres": 0.25, "progress": False}


def predict(setup, modality, source=None, split="train"):
    extra = {} if source is None else {"source": source}
    dataset = AntiUAVDataset(setup["root"], split)
    return predict_split(setup["model"], dataset, modality, device=torch.device("cpu"), **SETTINGS, **extra)


@pytest.mark.parametrize(
    "degradation",
    [
        Degradation("infrared", "crossover", 0, 0),
        Degradation("visible", "haze", 3, 0),
        Degradation("both", "offset", 4, 0),
    ],
)
def test_what_a_degradation_does_not_touch_is_the_clean_records_bit_for_bit(setup, degradation):
    # severity 0, another modality's corruption, and the offset (which lags only the visible stream)
    clean = predict(setup, "infrared")
    pd.testing.assert_frame_equal(predict(setup, "infrared", degradation.frames), clean, check_exact=True)
    settings = parse_settings(setup["cfg"])
    assert records_config(settings, "infrared", "train", degradation) == records_config(
        settings, "infrared", "train"
    )
    assert records(setup, "infrared", degradation=degradation)[0].key == records(setup, "infrared")[0].key


def test_a_corruption_gets_records_of_its_own_keyed_by_it(setup):
    clean_art, clean = records(setup, "visible")
    art, rec = records(setup, "visible", degradation=Degradation("visible", "noise", 4, 0))
    assert art.key != clean_art.key and art.meta["config"]["degradation"]["name"] == "noise"
    pd.testing.assert_frame_equal(
        rec[["sequence", "frame", "gt_exist"]], clean[["sequence", "frame", "gt_exist"]]
    )
    assert not np.allclose(rec["sigma2"], clean["sigma2"])  # the detector saw other frames
    strided_art, strided = records(
        setup, "visible", degradation=Degradation("visible", "noise", 4, 0), subsample=3
    )
    assert strided.frame.tolist() == [0, 3, 6, 9, 12, 15] * 2
    # frame t's corruption is frame t's whatever the stride: the strided rows are rows of the full run
    pd.testing.assert_frame_equal(
        strided.reset_index(drop=True), rec[rec.frame % 3 == 0].reset_index(drop=True)
    )


@pytest.mark.parametrize(
    ("modality", "degradation"),
    [
        ("visible", Degradation("both", "offset", 4, 0)),
        ("infrared", Degradation("infrared", "dropout", 4, 3)),
    ],
)
def test_a_temporal_corruptions_records_are_read_off_the_clean_ones_as_the_detector_gives_them(
    setup, modality, degradation
):
    art, rec = records(setup, modality, degradation=degradation)
    assert art.meta["result"]["shown_from"] == records(setup, modality)[0].key  # no detector run
    run = validate_records(predict(setup, modality, degradation.frames), "detector run")
    pd.testing.assert_frame_equal(rec, run, check_exact=False, rtol=0, atol=1e-6)
    strided = records(setup, modality, degradation=degradation, subsample=3)[1]
    pd.testing.assert_frame_equal(strided, rec[rec.frame % 3 == 0].reset_index(drop=True))


def test_per_frame_corruptions_share_one_decoded_pass_with_the_records_each_would_get_alone(
    setup, monkeypatch
):
    views = [Degradation("visible", "noise", 4, 0), Degradation("visible", "haze", 2, 1)]
    alone = [predict(setup, "visible", d.frames) for d in views]
    calls = []
    original = Sequence.frames
    monkeypatch.setattr(Sequence, "frames", lambda self, *a: calls.append(a) or original(self, *a))
    dataset = AntiUAVDataset(setup["root"], "train")
    sources = [d.frames for d in views]
    together = predict_views(
        setup["model"], dataset, "visible", sources, device=torch.device("cpu"), **SETTINGS
    )
    assert len(calls) == 2  # one decode per sequence of the tiny split, not one per corruption
    for a, b in zip(together, alone, strict=True):
        pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_infer_views_builds_the_missing_per_frame_streams_in_one_pass_under_their_own_keys(tmp_path, setup):
    store = ArtifactStore(tmp_path / "artifacts")
    weights = stored_weights(store, "evidential", setup["model"], "confident")
    views = [
        Degradation("visible", "noise", 3, 0),
        Degradation("visible", "motion_blur", 2, 0),
        Degradation("both", "dropout", 2, 0),
        Degradation("infrared", "blur", 2, 0),
    ]
    first = infer_stream(setup["cfg"], "visible", "train", weights, store, degradation=views[0], subsample=2)
    built = infer_views(setup["cfg"], "visible", "train", weights, store, views, subsample=2)
    assert built[0].key == first.key  # found, not rebuilt
    alone = ArtifactStore(tmp_path / "alone")
    alone_weights = stored_weights(alone, "evidential", setup["model"], "confident")
    for art, d in zip(built, views, strict=True):
        single = infer_stream(
            setup["cfg"], "visible", "train", alone_weights, alone, degradation=d, subsample=2
        )
        assert art.key == single.key
        pd.testing.assert_frame_equal(read_records(art.path), read_records(single.path), check_exact=True)
    assert built[2].meta["result"]["shown_from"] is not None  # the dropout is read off the clean records
    clean = infer_stream(setup["cfg"], "visible", "train", weights, store, subsample=2)
    assert built[3].key == clean.key  # another modality's corruption: the clean records
    assert built[1].meta["result"]["seconds"] > 0


def lost_frames(dataset, seed, modality="infrared"):
    maps = [frame_maps(q.num_frames, modality, "dropout", 4, seed=seed, sequence=q.name) for q in dataset]
    return np.concatenate([m[modality] == LOST for m in maps])


def test_lost_frames_are_no_detection_records_with_zero_conflict(setup):
    dataset = AntiUAVDataset(setup["root"], "train")
    seed = next(s for s in range(50) if lost_frames(dataset, s).any())  # segments are lost or frozen
    lost = lost_frames(dataset, seed)
    degradation = Degradation("infrared", "dropout", 4, seed)
    rec = records(setup, "infrared", degradation=degradation)[1]
    assert lost.any() and (~lost).any()
    assert (
        not rec["detected"][lost].any() and rec["detected"][~lost].all()
    )  # the detector finds something everywhere else
    assert (
        (rec["u"][lost] == 1).all()
        and (rec["b_uav"][lost] == 0).all()
        and np.isinf(rec["sigma2"][lost]).all()
    )
    clean = {"visible": records(setup, "visible")[0], "infrared": records(setup, "infrared")[0]}
    corrupted = {"infrared": records(setup, "infrared", degradation=degradation)[0]}
    paired = paired_views(clean, corrupted, 1)
    c = stream_conflict(paired, "vacuous")
    assert (c[lost] == 0).all() and (c[~lost] > 0).any()


def test_a_single_modality_corruption_leaves_the_other_streams_metrics_exactly_unchanged(setup):
    # visible dropout at s4: its lost frames become RGB no-detections, every other RGB frame detects
    dataset = AntiUAVDataset(setup["root"], "train")
    seed = next(s for s in range(50) if lost_frames(dataset, s, "visible").any())
    lost = lost_frames(dataset, seed, "visible")
    condition = Condition("visible", "dropout", 4)
    assert condition.touched(("infrared", "visible")) == ("visible",)
    clean = {m: records(setup, m)[0] for m in ("infrared", "visible")}
    corrupted = {"visible": records(setup, "visible", degradation=condition.degradation(seed))[0]}

    def metrics(method, streams):
        return evaluate_records({m: read_records(a.path) for m, a in streams.items()}, method, theta_cls=0.9)

    before, after = metrics("ir", clean), metrics("ir", {**clean, **corrupted})
    assert before == pytest.approx(after, nan_ok=True, rel=0, abs=0)
    # RGB: the confident detector reports the drone on every clean frame (recall 1, specificity 0);
    # under the dropout it reports nothing on exactly the lost frames.
    present = read_records(clean["visible"].path)["gt_exist"].to_numpy(bool)
    assert (present & lost).any() and (present & ~lost).any() and (~present & lost).any()
    rgb_before, rgb_after = metrics("rgb", clean), metrics("rgb", {**clean, **corrupted})
    assert rgb_before["recall"] == 1.0 and rgb_before["specificity"] == 0.0
    assert rgb_after["recall"] == pytest.approx((present & ~lost).sum() / present.sum())
    assert rgb_after["specificity"] == pytest.approx((~present & lost).sum() / (~present).sum())
