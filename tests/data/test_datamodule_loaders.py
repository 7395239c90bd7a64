"""Frame sampling, the training / validation Datasets and loaders, the stream iterator, determinism."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch
from datamodule_factory import (
    SIZES,
    SPLIT_LENGTHS,
    check_target_pixels,
    label_of,
    to_pixels,
    write_dataset,
)
from omegaconf import OmegaConf
from omegaconf.errors import ConfigAttributeError

import uavfuse.data.datamodule as datamodule
from uavfuse.data import AntiUAVDataset
from uavfuse.data.datamodule import SeededSampler, StreamDataModule, shard_size
from uavfuse.data.letterbox import scale_boxes_to_input, scale_boxes_to_original
from uavfuse.data.sampling import build_frame_index, sampled_frames
from uavfuse.data.stream import iter_split_batches, normalise_images, to_image_tensor
from uavfuse.data.stream_config import StreamDataConfig, as_stream_config
from uavfuse.errors import ConfigError

NO_AUGMENT = dict(hsv_h=0.0, hsv_s=0.0, hsv_v=0.0, translate=0.0, scale=0.0, fliplr=0.0)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("antiuav"))


def module(root, tmp_path, **overrides) -> StreamDataModule:
    cfg = dict(
        root=str(root),
        modality="visible",
        img_size=[64, 64],
        batch_size=4,
        num_workers=0,
        cache_dir=str(tmp_path),
    )
    cfg.update(overrides)
    dm = StreamDataModule(cfg)
    dm.setup("fit")
    return dm


def all_batches(loader) -> list[dict]:
    return list(iter(loader))


def test_sampled_frames_rule():
    np.testing.assert_array_equal(sampled_frames(10, 3), [0, 3, 6, 9])
    np.testing.assert_array_equal(sampled_frames(10, 3, 2), [0, 9])
    np.testing.assert_array_equal(sampled_frames(10, 3, 3), [0, 6, 9])  # positions round([0, 1.5, 3])
    np.testing.assert_array_equal(sampled_frames(10, 1, 20), np.arange(10))
    np.testing.assert_array_equal(sampled_frames(1, 5), [0])
    assert sampled_frames(0, 2).size == 0
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match="frame_stride"):
            sampled_frames(10, bad)
    with pytest.raises(ConfigError, match="max_frames_per_sequence"):
        sampled_frames(10, 1, 0)


def test_frame_index_carries_labels(root):
    ds = AntiUAVDataset(root, "train")
    index = build_frame_index(ds, "infrared", frame_stride=2, max_frames_per_sequence=5)
    assert index.names == ("seq_a", "seq_b")
    expected = [(0, t) for t in sampled_frames(12, 2, 5)] + [(1, t) for t in sampled_frames(7, 2, 5)]
    np.testing.assert_array_equal(np.stack((index.seq, index.frame), 1), expected)
    for i, (_, t) in enumerate(expected):
        exist, rect = label_of(int(t), SIZES["infrared"])
        assert index.exist[i] == exist
        if exist:
            np.testing.assert_array_equal(index.boxes[i], rect)
        else:
            assert np.isnan(index.boxes[i]).all()
    np.testing.assert_array_equal(index.frame_size, [SIZES["infrared"]] * 2)


def test_config_structured_and_validated(root):
    node = OmegaConf.structured(StreamDataConfig)
    with pytest.raises(ConfigAttributeError):
        node.unknown_key = 1
    with pytest.raises(ConfigError, match="root"):
        as_stream_config(node)
    node.root = str(root)
    cfg = as_stream_config(node)
    assert cfg == StreamDataConfig(root=str(root))
    assert (cfg.batch_size, cfg.hsv_h, cfg.hsv_s, cfg.hsv_v, cfg.translate, cfg.scale, cfg.fliplr) == (
        64,
        0.015,
        0.7,
        0.4,
        0.1,
        0.5,
        0.5,
    )
    assert StreamDataModule(cfg).img_size == (512, 640)
    assert StreamDataModule(dataclasses.replace(cfg, modality="visible")).img_size == (640, 640)
    for bad in (
        dict(modality="uv"),
        dict(img_size=[64]),
        dict(frame_stride=0),
        dict(scale=1.0),
        dict(fliplr=2),
    ):
        with pytest.raises(ConfigError):
            as_stream_config({"root": str(root), **bad})
    with pytest.raises(ConfigError, match="unknown data config keys"):
        as_stream_config({"root": str(root), "bogus": 1})


def test_train_targets_match_letterboxed_labels_without_augmentation(root, tmp_path):
    dm = module(root, tmp_path, **NO_AUGMENT)
    rows, seen = [], 0
    for batch in all_batches(dm.train_dataloader()):
        images, targets, meta = batch["images"], batch["targets"], batch["meta"]
        assert images.dtype == torch.uint8 and images.shape[1:] == (3, 64, 64)
        assert targets.dtype == torch.float32 and targets.shape[1] == 6
        assert (targets[:, 1] == 0).all()
        pixels = to_pixels(images)
        for i, (name, t) in enumerate(zip(meta["sequence"], meta["frame"], strict=True)):
            exist, (x, y, w, h) = label_of(int(t), SIZES["visible"])
            mine = targets[targets[:, 0] == i, 2:]
            assert len(mine) == int(exist)
            if exist:  # visible 96x54 -> 64x36, 14 px of padding on top; the label is clipped at x = 0
                x1, x2 = max(x, 0.0), x + w
                expected = [(x1 + x2) / 3, (y + h / 2) * 2 / 3 + 14, (x2 - x1) * 2 / 3, h * 2 / 3]
                np.testing.assert_allclose(mine[0].numpy(), expected, rtol=1e-6)
                check_target_pixels(pixels[i], mine[0].numpy())
            rows.append((name, int(t)))
        seen += len(meta["frame"])
    assert sorted(rows) == sorted((n, t) for n, k in SPLIT_LENGTHS["train"].items() for t in range(k))
    assert seen == len(dm.train_set) == 19


def test_train_augmentation_and_crop_keep_targets_on_the_drone(root, tmp_path):
    dm = module(
        root, tmp_path, modality="infrared", img_size=[64, 80], train_crop=32, crop_target_prob=1.0, hsv_v=0.0
    )
    assert dm.train_size == (32, 32)
    rows = 0
    for epoch in range(3):
        dm.train_dataloader().sampler.set_epoch(epoch)
        for batch in all_batches(dm.train_dataloader()):
            pixels = to_pixels(batch["images"])
            assert pixels.shape[1:] == (32, 32, 3)
            for image_index, _, cx, cy, w, h in batch["targets"].numpy():
                assert w >= 2 and h >= 2 and 0 <= cx - w / 2 and cx + w / 2 <= 32 and cy + h / 2 <= 32
                check_target_pixels(pixels[int(image_index)], np.array([cx, cy, w, h]))
                rows += 1
    assert rows > 0.6 * 3 * 16  # 16 present frames; few targets are lost to the affine jitter


def test_val_meta_inverts_exactly(root, tmp_path):
    dm = module(root, tmp_path)
    batches = all_batches(dm.val_dataloader())
    meta = {k: np.concatenate([b["meta"][k] for b in batches]) for k in batches[0]["meta"]}
    targets = [b["targets"] for b in batches]
    assert list(meta["sequence"]) == ["seq_c"] * 9 and list(meta["frame"]) == list(range(9))
    np.testing.assert_array_equal(meta["orig_size"], [[96, 54]] * 9)
    np.testing.assert_array_equal(meta["pad"], [[0, 14]] * 9)
    np.testing.assert_allclose(meta["ratio"], 2 / 3)
    present = meta["gt_exist"]
    np.testing.assert_array_equal(present, [label_of(t, SIZES["visible"])[0] for t in range(9)])
    assert np.isnan(meta["gt_box"][~present]).all()
    gt = meta["gt_box"][present]
    forward = scale_boxes_to_input(gt, meta["ratio"][present], meta["pad"][present], fmt="xywh")
    np.testing.assert_allclose(
        scale_boxes_to_original(forward, meta["ratio"][present], meta["pad"][present], fmt="xywh"),
        gt,
        atol=1e-12,
    )
    # the targets are these GT boxes in input pixels (xywh top-left -> centre; frame 1 clipped at x = 0)
    rows = torch.cat([torch.cat((t[:, :1] + 4 * k, t[:, 1:]), 1) for k, t in enumerate(targets)]).numpy()
    frames = np.flatnonzero(present)
    np.testing.assert_array_equal(rows[:, 0], frames)
    x1 = np.maximum(forward[:, 0], 0)
    np.testing.assert_allclose(rows[:, 2], (x1 + forward[:, 0] + forward[:, 2]) / 2, rtol=1e-6)
    np.testing.assert_allclose(rows[:, 3], forward[:, 1] + forward[:, 3] / 2, rtol=1e-6)
    back = scale_boxes_to_original(rows[:, 2:].astype(np.float64), (2 / 3, 2 / 3), (0, 14), fmt="xywh")
    np.testing.assert_allclose(back[:, 1], gt[:, 1] + gt[:, 3] / 2, atol=1e-4)


def test_stream_covers_every_frame_once_in_order(root):
    ds = AntiUAVDataset(root, "train")
    batches = list(iter_split_batches(ds, "infrared", img_size=(64, 80), batch_size=3, frame_stride=2))
    names = [n for b in batches for n in b["meta"]["sequence"]]
    frames = np.concatenate([b["meta"]["frame"] for b in batches])
    expected = [("seq_a", t) for t in range(0, 12, 2)] + [("seq_b", t) for t in range(0, 7, 2)]
    assert list(zip(names, frames.tolist(), strict=True)) == expected
    assert [len(b["meta"]["frame"]) for b in batches] == [3, 3, 3, 1]
    images = torch.cat([b["images"] for b in batches])
    assert images.shape == (10, 3, 64, 80) and images.dtype == torch.uint8
    # the same frames as sequential decoding + letterbox (IR 80x64 is already the input size)
    first = next(ds[0].frames("infrared", 0, 1))
    torch.testing.assert_close(images[0], to_image_tensor(first), rtol=0, atol=0)
    exist = np.concatenate([b["meta"]["gt_exist"] for b in batches])
    np.testing.assert_array_equal(exist, [label_of(t, SIZES["infrared"])[0] for _, t in expected])


def test_stream_matches_val_loader_without_cache(root, tmp_path):
    dm = StreamDataModule(
        dict(
            root=str(root),
            modality="visible",
            img_size=[64, 64],
            batch_size=4,
            num_workers=0,
            cache_dir=None,
            frame_stride=2,
        )
    )
    dm.setup("validate")
    loaded = all_batches(dm.val_dataloader())
    streamed = list(
        iter_split_batches(
            AntiUAVDataset(root, "val"), "visible", img_size=(64, 64), batch_size=4, frame_stride=2
        )
    )
    assert len(loaded) == len(streamed) == 2
    for a, b in zip(loaded, streamed, strict=True):
        torch.testing.assert_close(a["images"], b["images"], rtol=0, atol=0)
        assert a["meta"]["sequence"] == b["meta"]["sequence"]
        for key in ("frame", "orig_size", "ratio", "pad", "gt_exist", "gt_box"):
            np.testing.assert_array_equal(a["meta"][key], b["meta"][key])


def test_seed_fixes_order_and_augmentation(root, tmp_path):
    first = all_batches(module(root, tmp_path, seed=3).train_dataloader())
    again = all_batches(module(root, tmp_path, seed=3).train_dataloader())
    other = all_batches(module(root, tmp_path, seed=4).train_dataloader())
    for a, b in zip(first, again, strict=True):
        torch.testing.assert_close(a["images"], b["images"], rtol=0, atol=0)
        torch.testing.assert_close(a["targets"], b["targets"], rtol=0, atol=0)
        np.testing.assert_array_equal(a["meta"]["frame"], b["meta"]["frame"])
    order = [(n, t) for b in first for n, t in zip(b["meta"]["sequence"], b["meta"]["frame"], strict=True)]
    order_other = [
        (n, t) for b in other for n, t in zip(b["meta"]["sequence"], b["meta"]["frame"], strict=True)
    ]
    assert order != order_other and sorted(order) == sorted(order_other)
    # a new epoch reshuffles; set_epoch replays an epoch exactly
    sampler = SeededSampler(19, seed=3)
    epoch0, epoch1 = list(sampler), list(sampler)
    assert epoch0 != epoch1
    sampler.set_epoch(0)
    assert list(sampler) == epoch0


def test_frame_cache_built_once_per_root(root, tmp_path):
    dm = module(root, tmp_path, modality="infrared", img_size=None)
    folders = sorted(p for p in tmp_path.glob("*/512x640/train/*/infrared") if p.is_dir())
    assert [p.parent.name for p in folders] == ["seq_a", "seq_b"]
    stored = dm.frame_cache().read(dm.train_set.reader.dataset[0], "infrared", 0)
    assert stored.shape == (64, 80, 3)  # the 512x640 input enlarges 80x64 frames: stored at their own size
    assert len(list(folders[0].glob("*.jpg"))) == 12
    stamp = (folders[0] / "000001.jpg").stat().st_mtime_ns
    module(root, tmp_path, modality="infrared", img_size=None)
    assert (folders[0] / "000001.jpg").stat().st_mtime_ns == stamp
    assert dm.img_size == (512, 640)
    expected = np.tile([13.0 * 8, 10 * 8], (16, 1))  # 80x64 -> 640x512; frame 1: 6 of 13 px visible
    expected[1, 0] = expected[11, 0] = 6 * 8
    np.testing.assert_allclose(dm.train_box_wh(), expected)


def test_worker_loader_matches_main_process(root, tmp_path):
    main = all_batches(module(root, tmp_path, train_crop=32, seed=1).train_dataloader())
    worker = all_batches(module(root, tmp_path, train_crop=32, seed=1, num_workers=1).train_dataloader())
    assert len(main) == len(worker) == 5
    for a, b in zip(main, worker, strict=True):
        torch.testing.assert_close(a["images"], b["images"], rtol=0, atol=0)
        torch.testing.assert_close(a["targets"], b["targets"], rtol=0, atol=0)
        assert a["meta"]["sequence"] == b["meta"]["sequence"]


def test_network_input_normalisation_hand_computed():
    img = np.array([[[255, 0, 128], [0, 255, 51]]], dtype=np.uint8)  # [1, 2, 3]
    chw = to_image_tensor(img)
    assert chw.dtype == torch.uint8 and chw.shape == (3, 1, 2) and chw.is_contiguous()
    out = normalise_images(chw)
    assert out.dtype == torch.float32 and out.shape == (3, 1, 2)
    expected = [
        [[(1 - 0.485) / 0.229, (0 - 0.485) / 0.229]],
        [[(0 - 0.456) / 0.224, (1 - 0.456) / 0.224]],
        [[(128 / 255 - 0.406) / 0.225, (0.2 - 0.406) / 0.225]],
    ]
    np.testing.assert_allclose(out.numpy(), expected, rtol=1e-6, atol=1e-6)
    batch = normalise_images(to_image_tensor(np.stack([img, img[:, ::-1]])))
    assert batch.shape == (2, 3, 1, 2)
    torch.testing.assert_close(batch[0], out, rtol=0, atol=0)
    torch.testing.assert_close(batch[1], out.flip(-1), rtol=0, atol=0)
    with pytest.raises(ValueError, match="uint8"):
        to_image_tensor(img.astype(np.float32))
    with pytest.raises(ValueError, match="uint8"):
        normalise_images(out)


def test_the_package_exports_the_datamodule_lazily(root):
    import uavfuse.data

    light = "import sys, uavfuse.data; print(sorted({'torch', 'lightning'} & set(sys.modules)))"
    assert (
        subprocess.run([sys.executable, "-c", light], capture_output=True, text=True, check=True).stdout
        == "[]\n"
    )
    assert uavfuse.data.StreamDataModule is StreamDataModule
    assert uavfuse.data.StreamDataConfig is StreamDataConfig
    dm = uavfuse.data.StreamDataModule({"root": str(root), "num_workers": 0, "cache_dir": None})
    assert dm.config.root == str(root)
    with pytest.raises(AttributeError, match="NoSuchThing"):
        uavfuse.data.NoSuchThing  # noqa: B018


def test_sampler_shards_an_epoch_across_ddp_ranks(monkeypatch):
    whole = list(SeededSampler(10, seed=4))
    shards = []
    for rank in range(3):
        monkeypatch.setattr(datamodule, "distributed_shard", lambda rank=rank: (rank, 3))
        sampler = SeededSampler(10, seed=4)
        assert len(sampler) == 4 == shard_size(10, 3)
        shards.append(list(sampler))
    # rank r takes positions r, r + 3, ... of the epoch's permutation, wrapped around to 12 samples
    padded = whole + whole[:2]
    assert shards == [padded[0::3], padded[1::3], padded[2::3]]
    assert {i for shard in shards for i, _ in shard} == set(range(10))
    sampler = SeededSampler(10, seed=4)  # still rank 2 of 3
    sampler.skip_next(1)  # resuming rank 2 after its first sample
    assert list(sampler) == shards[2][1:]
