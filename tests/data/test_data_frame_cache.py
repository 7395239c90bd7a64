"""FrameCache: round trip against the decoded video, network resolution, idempotence, staleness,
interruption, pickling."""

import json
import os
import pickle

import numpy as np
import pytest
from video_factory import IR_SIZE, RGB_SIZE, frame_value, write_sequence, write_video

import uavfuse.data.frame_cache as frame_cache
from uavfuse.data import AntiUAVDataset, DatasetError, FrameCache
from uavfuse.data.datamodule import FrameReader
from uavfuse.data.letterbox import letterbox, resize_to_fit


@pytest.fixture
def seq(tmp_path):
    write_sequence(tmp_path / "data", "train", "s", n=7)
    return AntiUAVDataset(tmp_path / "data", "train")["s"]


def _listing(folder):
    return sorted(os.listdir(folder)) if folder.exists() else []


def test_round_trip_matches_decoded_frames(tmp_path, seq):
    cache = FrameCache(tmp_path / "cache")
    folder = cache.materialise(seq, "visible")
    assert folder == tmp_path / "cache" / "native" / "train" / "s" / "visible"
    assert _listing(folder) == [".source.json"] + [f"{i:06d}.jpg" for i in range(1, 8)]
    assert cache.is_complete(seq, "visible") and not cache.is_complete(seq, "infrared")
    decoded = list(seq.frames("visible"))
    for index in (3, 0, 6, 3):  # random order
        frame = cache.read(seq, "visible", index)
        assert frame.dtype == np.uint8 and frame.shape == (RGB_SIZE[1], RGB_SIZE[0], 3)
        assert np.abs(frame.astype(int) - decoded[index]).mean() < 2.0  # JPEG q95 vs decoded video
        assert abs(float(frame[12:, 12:].mean()) - frame_value(index)) < 4
        assert frame[2:6, 2:6, 0].mean() > 200 and frame[2:6, 2:6, 1:].mean() < 60  # RGB, red block
    ir = cache.read(seq, "infrared", 5)  # extracts on first use
    assert ir.shape == (IR_SIZE[1], IR_SIZE[0], 3) and cache.is_complete(seq, "infrared")
    for bad in (-1, 7):
        with pytest.raises(IndexError, match="out of range"):
            cache.read(seq, "visible", bad)


def test_network_resolution_cache_stores_the_letterboxed_size_per_img_size(tmp_path, seq):
    small = FrameCache(tmp_path / "cache", img_size=(16, 32))  # 40x30 RGB: r = min(16/30, 32/40)
    assert small.stored_size(RGB_SIZE) == (21, 16)  # round(40 * 16/30), round(30 * 16/30)
    folder = small.materialise(seq, "visible")
    assert folder == tmp_path / "cache" / "16x32" / "train" / "s" / "visible"
    manifest = json.loads((folder / ".source.json").read_text())
    assert manifest["img_size"] == [16, 32] and manifest["stored_size"] == [21, 16]
    assert manifest["frame_size"] == list(RGB_SIZE)
    decoded = list(seq.frames("visible"))
    for index in (0, 4):
        frame = small.read(seq, "visible", index)
        assert frame.shape == (16, 21, 3)
        assert np.abs(frame.astype(int) - resize_to_fit(decoded[index], (16, 32))).mean() < 3.0
    # another input size is another entry; the first one stays valid
    other = FrameCache(tmp_path / "cache", img_size=(24, 24))
    assert not other.is_complete(seq, "visible")
    assert other.read(seq, "visible", 1).shape == (18, 24, 3)
    assert _listing(tmp_path / "cache") == ["16x32", "24x24"] and small.is_complete(seq, "visible")
    # a frame the input would enlarge is stored at its own size
    assert FrameCache(tmp_path / "cache", img_size=(64, 64)).read(seq, "visible", 1).shape == (30, 40, 3)


def test_reader_from_the_cache_matches_letterboxing_the_decoded_frame(tmp_path, seq):
    dataset = seq.path.parent.parent
    data = AntiUAVDataset(dataset, "train")
    size = (32, 48)
    cached = FrameReader(data, "visible", size, FrameCache(tmp_path / "cache", img_size=size))
    direct = FrameReader(data, "visible", size, None)
    for index in (0, 3, 6):
        (img_c, ratio_c, pad_c), (img_d, ratio_d, pad_d) = cached.read(0, index), direct.read(0, index)
        assert img_c.shape == img_d.shape == (32, 48, 3)
        assert ratio_c == ratio_d and pad_c == pad_d  # the original frame's geometry, not the stored one's
        assert np.abs(img_c.astype(int) - img_d).mean() < 3.0
        _, ratio, pad = letterbox(list(seq.frames("visible"))[index], size)
        assert (ratio_c, pad_c) == (ratio, pad)
    with pytest.raises(ValueError, match="holds 16x32 frames"):
        FrameReader(data, "visible", size, FrameCache(tmp_path / "cache", img_size=(16, 32)))


def test_lower_quality_is_lossier_and_a_separate_entry(tmp_path, seq):
    decoded = list(seq.frames("infrared"))
    errors = {}
    for quality in (95, 10):
        cache = FrameCache(tmp_path / f"q{quality}", quality=quality)
        diffs = [np.abs(cache.read(seq, "infrared", i).astype(int) - decoded[i]).mean() for i in range(7)]
        errors[quality] = np.mean(diffs)
    assert errors[95] < errors[10]
    with pytest.raises(ValueError, match="quality"):
        FrameCache(tmp_path, quality=101)


def test_materialise_is_idempotent_and_detects_a_stale_source(tmp_path, seq):
    cache = FrameCache(tmp_path / "cache")
    folder = cache.materialise(seq, "infrared")
    stamp = (folder / "000001.jpg").stat().st_mtime_ns
    assert FrameCache(tmp_path / "cache").materialise(seq, "infrared") == folder  # a fresh process
    assert (folder / "000001.jpg").stat().st_mtime_ns == stamp  # not rewritten
    # replace the source video (same frame count, different bytes): the entry is stale
    write_video(seq.path / "infrared.mp4", 7, IR_SIZE, fps=30.0)
    fresh_seq = AntiUAVDataset(seq.path.parent.parent, "train")["s"]
    assert not FrameCache(tmp_path / "cache").is_complete(fresh_seq, "infrared")
    FrameCache(tmp_path / "cache").materialise(fresh_seq, "infrared")
    manifest = json.loads((folder / ".source.json").read_text())
    assert manifest["bytes"] == (seq.path / "infrared.mp4").stat().st_size
    assert _listing(folder.parent) == ["infrared"]  # no stale or temp folder left
    # another quality in the same cache folder is stale too
    assert not FrameCache(tmp_path / "cache", quality=80).is_complete(fresh_seq, "infrared")


def test_interrupted_extraction_leaves_nothing_that_looks_complete(tmp_path, seq, monkeypatch):
    cache = FrameCache(tmp_path / "cache")
    real_write = frame_cache._write_jpeg
    written = []

    def write_then_crash(path, bgr, quality):
        if len(written) == 3:
            raise KeyboardInterrupt("simulated crash mid-extraction")
        real_write(path, bgr, quality)
        written.append(path)

    monkeypatch.setattr(frame_cache, "_write_jpeg", write_then_crash)
    with pytest.raises(KeyboardInterrupt):
        cache.read(seq, "visible", 2)
    assert len(written) == 3 and all(path.parent.name.startswith(".visible.tmp-") for path in written)
    seq_dir = tmp_path / "cache" / "native" / "train" / "s"
    assert _listing(seq_dir) == []  # the temporary folder was removed, no final folder exists
    assert not cache.is_complete(seq, "visible")
    monkeypatch.setattr(frame_cache, "_write_jpeg", real_write)
    assert cache.read(seq, "visible", 2).shape == (RGB_SIZE[1], RGB_SIZE[0], 3)
    assert _listing(seq_dir) == ["visible"] and len(_listing(seq_dir / "visible")) == 8


def test_failed_jpeg_write_is_a_dataset_error(tmp_path, seq, monkeypatch):
    monkeypatch.setattr(frame_cache.cv2, "imwrite", lambda *args: False)
    with pytest.raises(DatasetError, match=r"000001.jpg: cannot write JPEG"):
        FrameCache(tmp_path / "cache").materialise(seq, "infrared")
    assert _listing(tmp_path / "cache" / "native" / "train" / "s") == []


def test_frames_folder_source_is_read_in_place(tmp_path):
    write_sequence(tmp_path / "data", "val", "j", n=4, form="frames")
    seq = AntiUAVDataset(tmp_path / "data", "val")["j"]
    cache = FrameCache(tmp_path / "cache")
    assert cache.materialise(seq, "infrared") == seq.path / "infrared"
    assert cache.is_complete(seq, "infrared") and not (tmp_path / "cache").exists()
    np.testing.assert_array_equal(cache.read(seq, "infrared", 2), list(seq.frames("infrared"))[2])
    native = FrameCache(tmp_path / "cache", img_size=(IR_SIZE[1], IR_SIZE[0]))  # already the stored size
    assert native.materialise(seq, "infrared") == seq.path / "infrared"


def test_frames_folder_that_needs_resizing_is_cached(tmp_path):
    write_sequence(tmp_path / "data", "val", "j", n=4, form="frames")
    seq = AntiUAVDataset(tmp_path / "data", "val")["j"]
    cache = FrameCache(tmp_path / "cache", img_size=(12, 16))
    assert cache.materialise(seq, "infrared") == tmp_path / "cache" / "12x16" / "val" / "j" / "infrared"
    assert cache.is_complete(seq, "infrared")
    assert cache.read(seq, "infrared", 3).shape == (12, 16, 3)  # 32x24 at r = 0.5


def test_cache_and_sequences_pickle_for_workers(tmp_path, seq):
    cache = FrameCache(tmp_path / "cache")
    cache.materialise(seq, "infrared")
    clone_cache, clone_seq = pickle.loads(pickle.dumps((cache, seq)))
    np.testing.assert_array_equal(clone_cache.read(clone_seq, "infrared", 4), cache.read(seq, "infrared", 4))
    assert vars(cache).keys() == {
        "cache_dir",
        "quality",
        "img_size",
        "_checked",
    }  # paths and plain values only
