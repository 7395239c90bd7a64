"""Per-modality training and validation data: ``StreamDataModule`` (Lightning), its Datasets and collate.

One sample = one frame of one modality (DESIGN.md §3, §8):

- train: frame → letterbox to ``img_size`` (H, W) → ``uavfuse.data.augment.augment_train`` (random
  scale/translate, optional ``train_crop`` × ``train_crop`` window placed around the target with
  probability ``crop_target_prob``, left-right flip, HSV jitter, box clip/filter) → uint8 [3, h, w].
- val / test: the full letterboxed frame, no augmentation, with the per-image meta of
  ``uavfuse.data.stream`` (sequence, frame, original size, ratio, pad, GT exist and GT box in original
  pixels) for the exact inverse mapping and scoring.

Batches (``collate_frames``): ``images`` uint8 [B, 3, h, w] (a quarter of float32's bytes to collate,
pass between processes and copy to a GPU; ``StreamDataModule.on_after_batch_transfer`` normalises them
on the training device into float32, ``uavfuse.data.stream.normalise_images``, as the reference YOLOv5
does, so a LightningModule fed by it sees the network input); ``targets`` float32 [M, 6] = (image index
in batch, class 0, cx, cy, w, h) in network-input pixels after letterbox/augment/crop — a
frame whose target is absent, or whose box keeps < 40 % of its area or a side < 2 px inside the
image, adds no row (label boxes are first clipped to the original frame, so the 40 % refer to the
visible part of the labelled box); ``meta``: dict of per-image NumPy columns / lists (train: only
``sequence`` and ``frame``, since crops and affine maps make ratio/pad meaningless there).

Sampling: ``uavfuse.data.sampling`` (``frame_stride`` and ``max_frames_per_sequence``, the same rule on
every split). Frames are read from a ``FrameCache`` (JPEGs stored at their letterboxed size for
``img_size``, so a loader decodes network-resolution frames and only pads them) under
``<cache_dir>/<sha256(resolved dataset root)[:16]>/<H>x<W>/``, one folder per dataset root as
``FrameCache`` requires (its entries are keyed by split and sequence name and validated against the
source video's path, size and mtime, so reruns reuse them and a changed video is re-extracted); ``setup``
extracts the configured modality of every sampled sequence once, in the main process.
``cache_dir=None`` decodes from the video per access (slow seeks; for tests and small data).

Determinism: ``SeededSampler`` draws, per epoch, a permutation and one augmentation seed per sample
from ``numpy.random.default_rng([seed, epoch])``; a sample's augmentation uses only its own seed, so a
seed gives the same batches whatever ``num_workers`` is. Under DDP it hands each rank its shard of that
permutation itself (the stages' trainers turn Lightning's sampler injection off, so every rank
validates the whole val split). The loaders get a ``torch.Generator``
seeded with ``seed``, from which torch seeds each worker's torch / NumPy / ``random`` state;
``seed_worker`` (the ``worker_init_fn``) seeds OpenCV's generator from it too. OpenCV runs
single-threaded in every process (set once, in the parent, at import): ``cv2.setNumThreads`` called
inside a forked worker blocks forever, and a forked copy of a live OpenCV thread pool can deadlock.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig
from torch.utils.data import DataLoader, Dataset, Sampler

from uavfuse.console import Progress
from uavfuse.data.augment import AugmentParams, augment_train, clip_and_filter
from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.frame_cache import FrameCache
from uavfuse.data.letterbox import letterbox, letterbox_geometry, scale_boxes_to_input
from uavfuse.data.sampling import FrameIndex, build_frame_index
from uavfuse.data.stream import normalise_images, resolve_img_size, to_image_tensor
from uavfuse.data.stream_config import StreamDataConfig, as_stream_config

# OpenCV's own thread pool does not survive fork(): a DataLoader worker forked after OpenCV ran in the
# parent can deadlock in it. Sequential OpenCV in every process (the DataLoader workers supply the
# parallelism) is the standard remedy, the one YOLOv5 itself applies.
cv2.setNumThreads(0)

__all__ = [
    "FrameReader",
    "FullFrameDataset",
    "SeededSampler",
    "StreamDataModule",
    "TrainFrameDataset",
    "collate_frames",
    "distributed_shard",
    "seed_worker",
    "shard_size",
]


class FrameReader:
    """Frame ``t`` of ``modality`` of sequence position ``s`` of a split, letterboxed to ``img_size``
    (picklable). With a cache (built for the same ``img_size``) it reads the stored frame, already at
    its letterboxed size, and only pads it; without one it decodes from the video and letterboxes."""

    def __init__(
        self, dataset: AntiUAVDataset, modality: str, img_size: tuple[int, int], cache: FrameCache | None
    ):
        if cache is not None and cache.img_size not in (None, tuple(img_size)):
            raise ValueError(f"frame cache holds {cache.resolution} frames, the reader needs {img_size}")
        self.dataset, self.modality, self.img_size, self.cache = dataset, modality, tuple(img_size), cache

    def read(self, seq_pos: int, frame: int) -> tuple[np.ndarray, tuple[float, float], tuple[int, int]]:
        """(uint8 RGB [H, W, 3] letterboxed image, ratio (r_w, r_h), pad (left, top)): ratio and pad map
        the original frame's pixels into the image, as :func:`~uavfuse.data.letterbox.letterbox`."""
        seq = self.dataset[seq_pos]
        if self.cache is None:
            return letterbox(next(iter(seq.frames(self.modality, frame, frame + 1))), self.img_size)
        img, _, _ = letterbox(self.cache.read(seq, self.modality, frame), self.img_size)
        geometry = letterbox_geometry(seq.track(self.modality).stream.frame_size, self.img_size)
        return img, geometry.ratio, geometry.pad


def _label_boxes(index: FrameIndex, i: int) -> np.ndarray:
    """Labelled box of index row i as xyxy [0 or 1, 4] in original pixels, clipped to the frame."""
    if not index.exist[i]:
        return np.zeros((0, 4), dtype=np.float64)
    x, y, w, h = index.boxes[i]
    width, height = index.frame_size[index.seq[i]]
    return np.clip(np.array([[x, y, x + w, y + h]]), 0.0, [width, height, width, height])


def _target_rows(boxes_xyxy: np.ndarray) -> torch.Tensor:
    """xyxy [n, 4] → float32 [n, 5] = (class 0, cx, cy, w, h)."""
    b = boxes_xyxy
    rows = np.stack(
        (
            np.zeros(len(b)),
            (b[:, 0] + b[:, 2]) / 2,
            (b[:, 1] + b[:, 3]) / 2,
            b[:, 2] - b[:, 0],
            b[:, 3] - b[:, 1],
        ),
        axis=1,
    )
    return torch.from_numpy(rows.astype(np.float32).reshape(-1, 5))


class TrainFrameDataset(Dataset):
    """Augmented training samples of a ``FrameIndex``.

    Item key: ``(i, draw_seed)`` from ``SeededSampler`` (augmentation seeded by ``draw_seed``) or a plain
    ``i`` (seeded by ``[seed, i]``). Item: ``{"image": uint8 [3, h, w], "targets": float32 [n, 5]
    (class, cx, cy, w, h), "meta": {"sequence", "frame"}}``.
    """

    def __init__(
        self,
        index: FrameIndex,
        reader: FrameReader,
        img_size: tuple[int, int],
        params: AugmentParams,
        seed: int = 0,
    ):
        self.index, self.reader, self.img_size, self.params, self.seed = index, reader, img_size, params, seed

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, key: int | tuple[int, int]) -> dict:
        i, draw = key if isinstance(key, tuple) else (key, None)
        rng = np.random.default_rng([self.seed, i] if draw is None else draw)
        frame = int(self.index.frame[i])
        img, ratio, pad = self.reader.read(int(self.index.seq[i]), frame)
        boxes = scale_boxes_to_input(_label_boxes(self.index, i), ratio, pad)
        img, boxes = augment_train(img, boxes, self.params, rng)
        return {
            "image": to_image_tensor(img),
            "targets": _target_rows(boxes),
            "meta": {"sequence": self.index.names[self.index.seq[i]], "frame": frame},
        }


class FullFrameDataset(Dataset):
    """Un-augmented full letterboxed frames of a ``FrameIndex`` with scoring meta (``uavfuse.data.stream``).

    Item: ``{"image": uint8 [3, H, W], "targets": float32 [n, 5], "meta": {...}}``; targets are the
    label clipped to the frame and filtered as in training (``min_side``, ``min_area_frac``).
    """

    def __init__(
        self,
        index: FrameIndex,
        reader: FrameReader,
        img_size: tuple[int, int],
        min_side: float = 2.0,
        min_area_frac: float = 0.4,
    ):
        self.index, self.reader, self.img_size = index, reader, img_size
        self.min_side, self.min_area_frac = min_side, min_area_frac

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        frame = int(self.index.frame[i])
        img, ratio, pad = self.reader.read(int(self.index.seq[i]), frame)
        boxes = scale_boxes_to_input(_label_boxes(self.index, i), ratio, pad)
        boxes = clip_and_filter(boxes, self.img_size, self.min_side, self.min_area_frac)
        return {
            "image": to_image_tensor(img),
            "targets": _target_rows(boxes),
            "meta": {
                "sequence": self.index.names[self.index.seq[i]],
                "frame": frame,
                "orig_size": self.index.frame_size[self.index.seq[i]],
                "ratio": ratio,
                "pad": pad,
                "gt_exist": bool(self.index.exist[i]),
                "gt_box": self.index.boxes[i],
            },
        }


_META_DTYPES = {"frame": np.int64, "orig_size": np.int64, "ratio": np.float64, "pad": np.int64}


def collate_frames(samples: list[dict]) -> dict:
    """Stack items into ``{"images": [B, 3, h, w], "targets": [M, 6], "meta": {column: list | ndarray}}``."""
    targets = [s["targets"] for s in samples]
    counts = torch.tensor([len(t) for t in targets], dtype=torch.int64)
    image_index = torch.repeat_interleave(torch.arange(len(samples), dtype=torch.float32), counts)
    meta: dict[str, Any] = {}
    for key, first in samples[0]["meta"].items():
        values = [s["meta"][key] for s in samples]
        meta[key] = values if isinstance(first, str) else np.asarray(values, dtype=_META_DTYPES.get(key))
    return {
        "images": torch.stack([s["image"] for s in samples]),
        "targets": torch.cat((image_index[:, None], torch.cat(targets).reshape(-1, 5)), dim=1),
        "meta": meta,
    }


def distributed_shard() -> tuple[int, int]:
    """(rank, world size) of this process when ``torch.distributed`` is initialised (DDP), else (0, 1)."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def shard_size(samples: int, world: int) -> int:
    """Samples each of ``world`` processes draws from an epoch of ``samples``: ``ceil(samples / world)``."""
    return math.ceil(samples / world)


class SeededSampler(Sampler):
    """Yields ``(index, draw_seed)`` for a random permutation of ``range(n)``, fixed by (seed, epoch).

    The epoch is the one last given to ``set_epoch`` (Lightning calls it before every epoch), else the
    number of completed passes. Under DDP (:func:`distributed_shard`, read when iterated) the permutation
    is extended cyclically to a multiple of the world size W and rank r takes its positions r, r + W, …
    (torch's ``DistributedSampler`` rule, so every rank yields :func:`shard_size` samples and the W
    shards together are one epoch); one process yields the whole permutation.
    """

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self.epoch, self.start = n, seed, 0, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def skip_next(self, samples: int) -> None:
        """The next pass starts at position ``samples`` of this process's shard (resuming a killed epoch)."""
        self.start = int(samples)

    def __len__(self) -> int:
        return shard_size(self.n, distributed_shard()[1])

    def __iter__(self) -> Iterator[tuple[int, int]]:
        rank, world = distributed_shard()
        rng = np.random.default_rng([self.seed, self.epoch])
        order = rng.permutation(self.n)
        draws = rng.integers(0, 2**63 - 1, size=self.n, dtype=np.int64)
        total = shard_size(self.n, world) * world
        order, draws = np.resize(order, total)[rank::world], np.resize(draws, total)[rank::world]
        start, self.start = self.start, 0
        self.epoch += 1
        return iter(zip(order[start:].tolist(), draws[start:].tolist(), strict=True))


class ResumableLoader(DataLoader):
    """The training DataLoader, resumable mid-epoch (Lightning's ``state_dict`` / ``load_state_dict``
    protocol): the state is the number of the epoch's batches the trainer has consumed (``consumed()``,
    read from its progress when a checkpoint is written, so batches a fetcher prefetched do not count);
    after ``load_state_dict`` the next pass of the :class:`SeededSampler` starts after them, without
    loading a skipped frame. Since every sample's augmentation is seeded by its position, a stage killed
    at any step and resumed sees exactly the batches an uninterrupted run sees."""

    def __init__(self, *args: Any, consumed: Callable[[], int], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._consumed = consumed

    def state_dict(self) -> dict[str, int]:
        return {"batches": int(self._consumed())}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        self.sampler.skip_next(int(state["batches"]) * int(self.batch_size))


def seed_worker(worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: seeds OpenCV's RNG from the worker's torch seed (torch itself seeds
    torch / NumPy / ``random`` per worker from the loader's generator)."""
    cv2.setRNGSeed(torch.initial_seed() % 2**31)


def frame_cache_root(cache_dir: str | Path, root: str | Path) -> Path:
    """``<cache_dir>/<sha256(resolved dataset root)[:16]>``: the frame caches of one dataset root."""
    root_key = hashlib.sha256(str(Path(root).expanduser().resolve()).encode()).hexdigest()[:16]
    return Path(cache_dir).expanduser() / root_key


class StreamDataModule(L.LightningDataModule):
    """Train / val / test loaders of one modality (module doc); ``setup`` indexes and caches the splits."""

    def __init__(self, config: StreamDataConfig | DictConfig | Mapping[str, Any]):
        super().__init__()
        self.config = as_stream_config(config)
        self.img_size = resolve_img_size(self.config.modality, self.config.img_size)
        self.train_set: TrainFrameDataset | None = None
        self.val_set: FullFrameDataset | None = None
        self.test_set: FullFrameDataset | None = None

    @property
    def train_size(self) -> tuple[int, int]:
        """(h, w) of training images: the crop, else ``img_size``."""
        crop = self.config.train_crop
        return self.img_size if crop is None else (crop, crop)

    def frame_cache(self) -> FrameCache | None:
        """The cache of this dataset root (None when ``cache_dir`` is None)."""
        if self.config.cache_dir is None:
            return None
        cache_root = frame_cache_root(self.config.cache_dir, self.config.root)
        return FrameCache(cache_root, self.config.jpeg_quality, self.img_size)

    def _index(self, split: str) -> tuple[FrameIndex, FrameReader]:
        cfg = self.config
        dataset = AntiUAVDataset(Path(cfg.root).expanduser(), split)
        index = build_frame_index(
            dataset,
            cfg.modality,
            frame_stride=cfg.frame_stride,
            max_frames_per_sequence=cfg.max_frames_per_sequence,
        )
        cache = self.frame_cache()
        if cache is not None:
            pending = [dataset[int(s)] for s in np.unique(index.seq)]
            pending = [seq for seq in pending if not cache.is_complete(seq, cfg.modality)]
            if pending:
                with Progress(cfg.modality, f"frame cache {split}", len(pending), "seq") as progress:
                    for seq in pending:
                        cache.materialise(seq, cfg.modality)
                        progress.advance()
        return index, FrameReader(dataset, cfg.modality, self.img_size, cache)

    def _full_frames(self, split: str) -> FullFrameDataset:
        index, reader = self._index(split)
        cfg = self.config
        return FullFrameDataset(index, reader, self.img_size, cfg.min_box_side, cfg.min_box_area_frac)

    def setup(self, stage: str | None = None) -> None:
        """Index (and cache) the splits the stage needs: fit → train + val, validate → val, test → test."""
        cfg = self.config
        if stage in (None, "fit") and self.train_set is None:
            index, reader = self._index(cfg.train_split)
            self.train_set = TrainFrameDataset(index, reader, self.img_size, cfg, cfg.seed)
        if stage in (None, "fit", "validate") and self.val_set is None:
            self.val_set = self._full_frames(cfg.val_split)
        if stage in (None, "test") and self.test_set is None:
            self.test_set = self._full_frames(cfg.test_split)

    def train_box_wh(self) -> np.ndarray:
        """float64 [N, 2] (w, h) of the training split's labelled boxes (present frames, clipped to the
        frame) in letterboxed input pixels, before augmentation; for the anchor refit."""
        if self.train_set is None:
            self.setup("fit")
        index = self.train_set.index
        ratios = np.array([letterbox_geometry(size, self.img_size).ratio for size in index.frame_size])
        present = index.exist
        x, y, w, h = index.boxes[present].T
        width, height = index.frame_size[index.seq[present]].T
        visible_wh = np.stack(
            (np.minimum(x + w, width) - np.maximum(x, 0), np.minimum(y + h, height) - np.maximum(y, 0)),
            axis=1,
        )
        return np.clip(visible_wh, 0, None) * ratios[index.seq[present]]

    def _loader(
        self, dataset: Dataset, sampler: Sampler | None, loader: type = DataLoader, **extra
    ) -> DataLoader:
        cfg = self.config
        return loader(
            dataset,
            batch_size=cfg.batch_size,
            sampler=sampler,
            shuffle=False,
            num_workers=cfg.num_workers,
            collate_fn=collate_frames,
            pin_memory=cfg.pin_memory and torch.cuda.is_available(),
            persistent_workers=cfg.persistent_workers and cfg.num_workers > 0,
            worker_init_fn=seed_worker,
            generator=torch.Generator().manual_seed(cfg.seed),
            **extra,
        )

    def _require(self, dataset: Dataset | None, stage: str) -> Dataset:
        if dataset is None:
            raise RuntimeError(f"StreamDataModule.setup({stage!r}) must run before this loader is requested")
        return dataset

    def train_dataloader(self) -> DataLoader:
        dataset = self._require(self.train_set, "fit")
        sampler = SeededSampler(len(dataset), self.config.seed)
        return self._loader(dataset, sampler, ResumableLoader, consumed=self._consumed_batches)

    def _consumed_batches(self) -> int:
        """Batches of the current epoch the trainer has processed (0 without a trainer)."""
        trainer = self.trainer
        return 0 if trainer is None else int(trainer.fit_loop.epoch_loop.batch_progress.current.processed)

    def on_after_batch_transfer(self, batch: dict[str, Any], dataloader_idx: int) -> dict[str, Any]:
        """The loaders' uint8 images, once on the training device, normalised into the network input."""
        return {**batch, "images": normalise_images(batch["images"])}

    def val_dataloader(self) -> DataLoader:
        return self._loader(self._require(self.val_set, "validate"), None)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self._require(self.test_set, "test"), None)
