"""Training orchestration of a study: each (seed, modality) stream's stages and records, then the gates.

Every output is an artifact (``uavfuse.workflow.artifacts``), so a second invocation, or an evaluation
job of a sweep, reuses what exists and trains nothing. :func:`build_streams` trains the streams side
by side in spawned processes (``stream_workers``, :mod:`uavfuse.workflow.workers`); :func:`train_seed`
then collects (or builds, in process) a seed's records on every split and a gate per encoding.
"""

from __future__ import annotations

from collections.abc import Sequence

from omegaconf import DictConfig, OmegaConf

from uavfuse.config import stream_cfg
from uavfuse.errors import ConfigError
from uavfuse.names import EVAL_SPLITS, SPLITS
from uavfuse.records.paired import PairedFrames, pair_records
from uavfuse.records.schema import read_records
from uavfuse.workflow.artifacts import Artifact, ArtifactStore, MissingArtifactError
from uavfuse.workflow.inference import infer_stream
from uavfuse.workflow.settings import parse_settings
from uavfuse.workflow.trained import SeedArtifacts, write_gate, write_streams
from uavfuse.workflow.training import train_gate, train_precision, train_stream
from uavfuse.workflow.workers import run_in_workers


def build_stream(
    cfg: DictConfig, modality: str, seed: int, store: ArtifactStore
) -> tuple[dict[str, Artifact], dict[str, Artifact]]:
    """One stream's stages, then its records on every split (reused if present): ``({stage: artifact},
    {split: records})``."""
    settings = parse_settings(stream_cfg(cfg, modality))  # once: parsing costs a tenth of a second
    stages = train_stream(settings, modality, seed, store)
    weights = stages["evidential"]
    return stages, {split: infer_stream(settings, modality, split, weights, store) for split in SPLITS}


def stream_is_built(cfg: DictConfig, modality: str, seed: int, store: ArtifactStore) -> bool:
    """Whether every artifact of :func:`build_stream` exists (checked without building anything)."""
    try:
        build_stream(cfg, modality, seed, ArtifactStore(store.root, read_only=True))
    except MissingArtifactError:
        return False
    return True


def _build_stream_process(cfg: dict, modality: str, seed: int, store_root: str) -> None:
    build_stream(OmegaConf.create(cfg), modality, seed, ArtifactStore(store_root))


def build_streams(cfg: DictConfig, store: ArtifactStore) -> None:
    """Build every (seed, modality) stream of ``cfg`` in ``cfg.stream_workers`` spawned processes
    (:func:`uavfuse.workflow.workers.run_in_workers`: two single-threaded streams train about 1.4× faster
    than one after the other on a 2-core CPU). A no-op for one worker or when everything is built:
    :func:`train_seed` then builds (or reuses) the streams in process. The artifact store's locks keep
    concurrent builders apart."""
    workers = cfg.get("stream_workers")
    workers = 1 if workers is None else int(workers)
    if workers < 1:
        raise ConfigError(f"stream_workers must be >= 1, got {workers}")
    if workers == 1 or store.read_only:
        return
    tasks = [(m, int(seed)) for seed in cfg.seeds for m in cfg.modalities]
    tasks = [(m, seed) for m, seed in tasks if not stream_is_built(cfg, m, seed, store)]
    workers = min(workers, len(tasks))
    if workers <= 1:
        return
    resolved = OmegaConf.to_container(cfg, resolve=True)
    # every process trains with this process's answer to train.precision=auto (keys agree)
    first = stream_cfg(cfg, tasks[0][0])
    resolved["train"]["precision"] = train_precision(parse_settings(first), tasks[0][0]).value
    root = str(store.root)
    run_in_workers(_build_stream_process, [(resolved, m, seed, root) for m, seed in tasks], workers)


def train_seed(
    cfg: DictConfig, seed: int, store: ArtifactStore, *, gate_encodings: Sequence[str] = ()
) -> SeedArtifacts:
    """Both streams' stages and records on every split, then one gate per encoding in
    ``gate_encodings``, for ``seed`` (reused if present); each recorded in the study's manifest
    (:mod:`uavfuse.workflow.trained`), from which everything outside training opens them."""
    records: dict[str, dict[str, Artifact]] = {s: {} for s in SPLITS}
    stages, trained = {}, {}
    for modality in cfg.modalities:
        stages[modality], by_split = build_stream(cfg, modality, seed, store)
        for split, artifact in by_split.items():
            records[split][modality] = artifact
        result = stages[modality]["evidential"].meta["result"]  # as trained ("unknown": not kept then)
        trained[modality] = {k: result.get(k, "unknown") for k in ("precision", "accelerator", "git_sha")}
    gates = {e: train_gate(cfg, seed, records["train"], store, encoding=e) for e in gate_encodings}
    if not store.read_only:
        write_streams(store.root, cfg.study, seed, stages, records, trained)
        for encoding, gate in gates.items():
            write_gate(store.root, cfg.study, seed, encoding, gate, records["train"])
    return SeedArtifacts(records, gates)


def paired_splits(
    seed_artifacts: SeedArtifacts, splits: Sequence[str] = EVAL_SPLITS
) -> dict[str, PairedFrames]:
    return {
        s: pair_records({m: read_records(a.path) for m, a in seed_artifacts.records[s].items()})
        for s in splits
    }
