"""The training budget of one seed: optimizer steps and samples of every stage phase of every stream,
from the stage configs and the size of the training split alone (no frame is decoded, nothing is written).

Samples per epoch of a detector stage: the stream's training frame index (``data.train_split``,
``frame_stride``, ``max_frames_per_sequence``) — :func:`~uavfuse.data.sampling.build_frame_index` on
the dataset at ``data.root``, or, when the study generates a synthetic set that is not there yet
(``dataset.generate`` and a missing or empty root), the same sampling rule
(:func:`~uavfuse.data.sampling.sampled_frames`) over the sequence lengths the generator will draw
(:func:`~uavfuse.data.synth.sequence.plan_sequence`, no pixels). Steps per epoch and per phase are the
stage code's own rules (:func:`~uavfuse.stages.common.steps_per_epoch`, the stage class's
``phase_steps``); under DDP over ``trainer.devices`` processes each rank takes its shard of an epoch
(:func:`~uavfuse.data.datamodule.shard_size`), so steps count per rank and images = steps × batch ×
accumulate × devices (the partial last batch of an epoch counted whole). The gate learns from the
paired train-split records (every :func:`~uavfuse.workflow.inference.records_stride`-th frame),
``train.gate.epochs`` passes of batches of ``train.gate.batch_size``, one gate per opinion encoding (what
``uavfuse train`` trains).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig

from uavfuse.config import stream_cfg
from uavfuse.data.datamodule import shard_size
from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.sampling import build_frame_index, sampled_frames
from uavfuse.data.stream_config import StreamDataConfig
from uavfuse.data.synth.config import SynthConfig, as_synth_config
from uavfuse.data.synth.sequence import plan_sequence
from uavfuse.evidential import ENCODINGS
from uavfuse.stages.common import steps_per_epoch
from uavfuse.workflow.datasets import check_dataset
from uavfuse.workflow.inference import records_stride
from uavfuse.workflow.settings import Settings, parse_settings
from uavfuse.workflow.training import STAGE_CLASSES, STREAM_STAGES

GATE = "gate"
BOTH = "both"


@dataclass(frozen=True)
class PhaseBudget:
    """One training phase of one stream (the gate: of both streams, per encoding): ``samples`` per epoch
    (frames; the gate's: records), the optimizer ``steps`` of the phase, its ``batch`` and ``accumulate``,
    ``start``, the stage's step at which the phase begins, and ``devices``, the processes that train it
    side by side (DDP; each takes its shard of every epoch and makes every step)."""

    stage: str
    phase: str
    stream: str
    samples: int
    steps_per_epoch: int
    steps: int
    batch: int
    accumulate: int
    start: int
    devices: int = 1

    @property
    def label(self) -> str:
        """``baseline``, ``gaussian head``, ``gate vacuous``, …"""
        return self.stage if self.phase == "train" else f"{self.stage} {self.phase}"

    @property
    def images(self) -> int:
        """Samples the phase processes: steps × batch × accumulate × devices."""
        return self.steps * self.batch * self.accumulate * self.devices


class SplitFrames:
    """Where the study's split sizes come from (module docs); a missing real dataset is the
    DatasetError of :func:`~uavfuse.workflow.datasets.check_dataset`, naming ``data.root``."""

    def __init__(self, cfg: DictConfig) -> None:
        self.root = Path(cfg.data.root).expanduser()
        generates = bool(cfg.dataset.generate) and not (self.root.is_dir() and any(self.root.iterdir()))
        self.synth: SynthConfig | None = as_synth_config(cfg.dataset.synth) if generates else None
        if self.synth is None:
            check_dataset(cfg)

    @property
    def source(self) -> str:
        if self.synth is None:
            return f"the dataset at {self.root}"
        return (
            f"the synthetic set synth={self.synth.name}, to be generated at {self.root} before the jobs start"
        )

    def lengths(self, split: str) -> list[int]:
        """Paired frames of every sequence of ``split``."""
        if self.synth is None:
            return [seq.num_frames for seq in AntiUAVDataset(self.root, split)]
        return [
            plan_sequence(self.synth, split, i).n_frames for i in range(getattr(self.synth.splits, split))
        ]

    def training_frames(self, data: StreamDataConfig, modality: str) -> int:
        """Frames in one epoch of ``modality``'s detector stages."""
        if self.synth is None:
            dataset = AntiUAVDataset(Path(data.root).expanduser(), data.train_split)
            index = build_frame_index(
                dataset,
                modality,
                frame_stride=data.frame_stride,
                max_frames_per_sequence=data.max_frames_per_sequence,
            )
            return len(index)
        sampled = (
            sampled_frames(n, data.frame_stride, data.max_frames_per_sequence)
            for n in self.lengths(data.train_split)
        )
        return sum(int(frames.size) for frames in sampled)

    def record_frames(self, split: str, stride: int) -> int:
        """Records of one stream on ``split`` (every ``stride``-th paired frame)."""
        return sum(int(sampled_frames(n, stride).size) for n in self.lengths(split))


def _stream_rows(settings: Settings, modality: str, frames: SplitFrames) -> list[PhaseBudget]:
    samples = frames.training_frames(settings.data, modality)
    devices = settings.trainer.devices
    rows = []
    for stage in STREAM_STAGES:
        stage_cfg = getattr(settings.train, stage)
        per_epoch = steps_per_epoch(shard_size(samples, devices), stage_cfg.batch_size, stage_cfg.accumulate)
        start = 0
        for phase, steps in STAGE_CLASSES[stage].phase_steps(stage_cfg, per_epoch).items():
            rows.append(
                PhaseBudget(
                    stage,
                    phase,
                    modality,
                    samples,
                    per_epoch,
                    steps,
                    stage_cfg.batch_size,
                    stage_cfg.accumulate,
                    start,
                    devices,
                )
            )
            start += steps
    return rows


def _gate_rows(cfg: DictConfig, frames: SplitFrames) -> list[PhaseBudget]:
    settings = parse_settings(cfg)
    gate = settings.train.gate
    records = frames.record_frames("train", records_stride(settings, "train"))
    per_epoch = steps_per_epoch(records, gate.batch_size)
    steps = gate.epochs * per_epoch
    return [
        PhaseBudget(GATE, encoding, BOTH, records, per_epoch, steps, gate.batch_size, 1, 0)
        for encoding in ENCODINGS
    ]


@dataclass(frozen=True)
class TrainingBudget:
    """Every phase one seed trains (streams in ``modalities`` order, then the gates), where the split
    sizes came from, and each stream's validated settings (``stream_overrides`` applied)."""

    phases: tuple[PhaseBudget, ...]
    data: str
    settings: dict[str, Settings]


def training_budget(cfg: DictConfig) -> TrainingBudget:
    """The budget of one seed of the study ``cfg`` (module docs)."""
    frames = SplitFrames(cfg)
    settings = {m: parse_settings(stream_cfg(cfg, m)) for m in cfg.modalities}
    rows = [row for m, stream in settings.items() for row in _stream_rows(stream, m, frames)]
    return TrainingBudget(tuple(rows + _gate_rows(cfg, frames)), frames.source, settings)
