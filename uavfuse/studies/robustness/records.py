"""The records a robustness study reads: the main job's, and each corrupted stream's, per seed.

Everything the main job trained is opened from the study's manifest (:mod:`uavfuse.workflow.trained`), so
this study retrains nothing: a missing detector, gate or clean records is an error that says to run the
main job first.
The corrupted streams' records (:func:`uavfuse.workflow.inference.infer_stream` under a
:class:`~uavfuse.degrade.Degradation`, every ``subsample``-th record frame of their split) are
artifacts of their own, built once in the study's worker processes and reused by a rerun: one task per
(seed, modality, split), whose per-frame corruptions share one pass over the split
(:func:`uavfuse.workflow.inference.infer_views`: each frame decoded once), the scored split's first
and the larger ones first within a split.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from omegaconf import DictConfig

from uavfuse.config import stream_cfg
from uavfuse.degrade import Degradation
from uavfuse.records.paired import PairedFrames, pair_records
from uavfuse.records.schema import read_records
from uavfuse.studies.robustness.conditions import Condition
from uavfuse.workflow.artifacts import Artifact, ArtifactStore, MissingArtifactError
from uavfuse.workflow.inference import infer_stream, infer_views
from uavfuse.workflow.settings import Settings, parse_settings
from uavfuse.workflow.trained import TrainedSeed


@dataclass(frozen=True)
class CorruptedStream:
    """The records of ``modality``'s detector of ``seed`` on every ``subsample``-th record frame of
    ``split`` under ``degradation``, stored under the stream name ``view`` (the modality itself, or an
    extra view's name)."""

    seed: int
    modality: str
    split: str
    degradation: Degradation
    view: str
    subsample: int


@dataclass(frozen=True)
class SeedInputs:
    """One seed's trained streams: weights per modality, clean records [split][modality], gates per
    encoding (from the main job)."""

    seed: int
    weights: Mapping[str, Artifact]
    clean: Mapping[str, Mapping[str, Artifact]]
    gates: Mapping[str, Artifact]


def trained_inputs(cfg: DictConfig, seed: int, encodings: Sequence[str]) -> SeedInputs:
    """``seed``'s artifacts of the main job, opened from the study's manifest (a MissingTrainedError
    naming what is missing and the command that builds it)."""
    trained = TrainedSeed.open(cfg.paths.artifacts, cfg.study, seed)
    seed_artifacts = trained.seed_artifacts(encodings)
    weights = {m: trained.detector(m) for m in cfg.modalities}
    return SeedInputs(seed, weights, seed_artifacts.records, seed_artifacts.gates)


def stream_settings(cfg: DictConfig) -> dict[str, Settings]:
    """Each modality's parsed stream settings (what its records' keys are made of), parsed once."""
    return {m: parse_settings(stream_cfg(cfg, m)) for m in cfg.modalities}


def _infer(settings: Settings, stream: CorruptedStream, weights: Artifact, store: ArtifactStore) -> Artifact:
    return infer_stream(
        settings,
        stream.modality,
        stream.split,
        weights,
        store,
        degradation=stream.degradation,
        subsample=stream.subsample,
        progress=False,
    )


def _infer_group(settings: Settings, streams: Sequence[CorruptedStream], weights: Artifact, root: str):
    """The records of ``streams`` (one seed, modality, split and subsample) into the store at ``root``."""
    first = streams[0]
    infer_views(
        settings,
        first.modality,
        first.split,
        weights,
        ArtifactStore(root),
        [s.degradation for s in streams],
        subsample=first.subsample,
        progress=False,
    )


def corrupted_records(
    cfg: DictConfig,
    streams: Sequence[CorruptedStream],
    inputs: Mapping[int, SeedInputs],
    in_workers: Callable[[Callable[..., Any], list[tuple]], Any],
) -> dict[CorruptedStream, Artifact]:
    """Each stream's records artifact, building the missing ones by ``in_workers(fn, tasks)`` (the
    study's worker processes: :meth:`uavfuse.studies.base.Study.in_workers`), one task per (seed,
    modality, split) (module docs)."""
    root = str(cfg.paths.artifacts)
    lookup = ArtifactStore(root, read_only=True)
    by_modality = stream_settings(cfg)

    def weights(stream: CorruptedStream) -> Artifact:
        return inputs[stream.seed].weights[stream.modality]

    def find(stream: CorruptedStream) -> Artifact | None:
        try:
            return _infer(by_modality[stream.modality], stream, weights(stream), lookup)
        except MissingArtifactError:
            return None

    found = {s: find(s) for s in dict.fromkeys(streams)}
    groups: dict[tuple, list[CorruptedStream]] = {}
    for s in (s for s, artifact in found.items() if artifact is None):
        groups.setdefault((s.seed, s.modality, s.split, s.subsample), []).append(s)
    if groups:
        largest_first = sorted(groups.values(), key=lambda g: (g[0].split != "val", len(g)), reverse=True)
        tasks = [(by_modality[g[0].modality], g, weights(g[0]), root) for g in largest_first]
        in_workers(_infer_group, tasks)
        found.update({s: find(s) for group in groups.values() for s in group})
    return found


def condition_streams(
    condition: Condition, seed: int, modalities: Sequence[str], split: str, subsample: int
) -> list[CorruptedStream]:
    """The corrupted streams ``condition`` needs for ``seed`` on every ``subsample``-th record frame of
    ``split`` (none when clean)."""
    degradation = condition.degradation(seed)
    return [CorruptedStream(seed, m, split, degradation, m, subsample) for m in condition.touched(modalities)]


@functools.lru_cache(maxsize=16)
def _records(path: Path) -> pd.DataFrame:
    """An artifact's records, read (and validated) once: the clean ones pair with every condition."""
    return read_records(path)


def paired_views(
    clean: Mapping[str, Artifact],
    corrupted: Mapping[str, Artifact],
    frame_stride: int,
) -> PairedFrames:
    """The streams' records paired on every ``frame_stride``-th frame: the ``corrupted`` views' records
    (view name → artifact) in place of, or beside, the ``clean`` ones."""
    views = {**clean, **corrupted}
    paired = pair_records({name: _records(a.path) for name, a in views.items()})
    return paired.take(paired.frame % frame_stride == 0)
