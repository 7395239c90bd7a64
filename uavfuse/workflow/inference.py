"""Records as an artifact: a trained stream over one split → ``records.parquet`` (schema
:mod:`uavfuse.records.schema`), built once per (config, weights) by
:func:`uavfuse.records.inference.predict_split`.

Frames: every ``data.frame_stride``-th paired frame of every sequence; on the train split, whose
records only train the gate, every ``data.frame_stride × train.gate.record_stride``-th. Batches of
``trainer.infer_batch_size`` on the device of ``trainer.accelerator``; confidence threshold
``model.conf_thres``. The meta records the wall time of the whole split (``seconds``), which Table 7's
FPS (val, test) reads.

Under a corruption (``degradation``, :class:`uavfuse.degrade.Degradation`, evaluation only) the
detector is shown the corrupted frames, and the key's config gains the degradation; one that does not
touch this stream (another modality's, or severity 0) is the clean records' key, so nothing is
computed twice. A temporal one (dropout, offset) only changes which frame the detector is shown, so where
the clean records hold every frame (record frame stride 1) its records are read off them
(:func:`uavfuse.records.shown.shown_records`, exact; meta ``shown_from``: the clean records' key) instead of
running the detector again. :func:`infer_views` builds several per-frame corruptions of one stream in one
pass over the split, each recorded frame decoded once for all of them (the same records as one
:func:`infer_stream` each; meta ``seconds``: the pass's time divided by the corruptions it built).

Artifact key: stage ``records``, config = the dataset's content fingerprint, modality, input size, frame
stride, split and confidence threshold (and the degradation, if any); upstream = the weights artifact.
The weights must come from a network with both heads (the evidential stage), since a record needs an
opinion and a variance.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.fingerprint import dataset_fingerprint
from uavfuse.data.stream import clean_frames, resolve_img_size
from uavfuse.degrade import Degradation
from uavfuse.detector import resolve_device
from uavfuse.errors import ConfigError
from uavfuse.records.inference import predict_views
from uavfuse.records.schema import RECORDS_FILE, read_records, write_records
from uavfuse.records.shown import shown_records
from uavfuse.workflow.artifacts import Artifact, ArtifactStore, artifact_key
from uavfuse.workflow.networks import load_stage_model
from uavfuse.workflow.settings import Settings, parse_settings

RECORDS_STAGE = "records"


def records_stride(settings: Settings, split: str) -> int:
    """Every how many paired frames of each sequence of ``split`` a record is made (module docs)."""
    return settings.data.frame_stride * (settings.train.gate.record_stride if split == "train" else 1)


def records_config(
    settings: Settings,
    modality: str,
    split: str,
    degradation: Degradation | None = None,
    subsample: int = 1,
) -> dict[str, Any]:
    """What a records artifact depends on besides its weights (the artifact key's config): every
    ``subsample``-th of the split's record frames, under ``degradation`` where it touches ``modality``."""
    data = settings.data
    config = {
        "dataset": dataset_fingerprint(data.root),
        "modality": modality,
        "img_size": list(resolve_img_size(modality, data.img_size)),
        "frame_stride": records_stride(settings, split) * subsample,
        "split": split,
        "conf_thres": settings.model.conf_thres,
    }
    if degradation is not None and degradation.touches(modality):
        config["degradation"] = degradation.key()
    return config


def _check_heads(weights: Artifact) -> None:
    """ConfigError unless ``weights`` holds a detector with both heads (a record needs both)."""
    model_cfg = weights.meta["result"].get("model", {})
    if not (model_cfg.get("gaussian") and model_cfg.get("evidential")):
        raise ConfigError(
            f"{weights.path}: records need a detector with Gaussian and evidential heads "
            f"(an evidential-stage artifact), got stage {weights.stage!r}"
        )


def _label(modality: str, weights: Artifact) -> str:
    seed = weights.meta["config"].get("seed")  # the stream's, for the console lines
    return modality if seed is None else f"{modality} seed {seed}"


def _predict(settings: Settings, modality: str, split: str, weights: Artifact, sources, config, progress):
    """The records of each of ``sources`` (frame sources) under ``config`` (:func:`records_config`)."""
    return predict_views(
        load_stage_model(weights),
        AntiUAVDataset(Path(settings.data.root).expanduser(), split),
        modality,
        sources,
        img_size=tuple(config["img_size"]),
        frame_stride=config["frame_stride"],
        batch_size=settings.trainer.infer_batch_size,
        conf_thres=config["conf_thres"],
        device=resolve_device(settings.trainer.accelerator),
        label=_label(modality, weights),
        progress=progress,
    )


def _stored(store: ArtifactStore, config, weights: Artifact, make, shown_from: Artifact | None = None):
    """The records artifact of ``config`` from ``weights``, ``make()`` → (records, seconds) if missing."""
    modality, split = config["modality"], config["split"]

    def build(workdir: Path) -> dict[str, Any]:
        records, seconds = make()
        write_records(records, workdir / RECORDS_FILE)
        return {
            "modality": modality,
            "split": split,
            "frames": len(records),
            "weights_stage": weights.stage,
            "seconds": seconds,
            "frames_per_s": len(records) / seconds if seconds > 0 else None,
            "shown_from": None if shown_from is None else shown_from.key,
        }

    artifact, _ = store.get_or_build(RECORDS_STAGE, config, build, upstream={"weights": weights.key})
    return artifact


def _timed(fn):
    started = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - started


def infer_stream(
    cfg: DictConfig | Mapping[str, Any] | Settings,
    modality: str,
    split: str,
    weights: Artifact,
    store: ArtifactStore,
    *,
    degradation: Degradation | None = None,
    subsample: int = 1,
    progress: bool = True,
) -> Artifact:
    """Records of ``modality`` on ``split`` from the detector in ``weights`` (an evidential-stage artifact),
    built once per (config, weights) and reused; ``degradation`` and ``subsample`` as in
    :func:`records_config`, ``progress`` False prints no console lines. Payload ``records.parquet``; meta
    ``result``: ``modality``, ``split``, ``frames``, ``weights_stage``, ``seconds``, ``frames_per_s``,
    ``shown_from``."""
    settings = parse_settings(cfg)
    config = records_config(settings, modality, split, degradation, subsample)
    _check_heads(weights)
    if "degradation" in config and not degradation.per_frame and records_stride(settings, split) == 1:
        clean = infer_stream(settings, modality, split, weights, store, progress=progress)
        path = clean.path / RECORDS_FILE

        def shown():  # the clean records re-indexed by the frame maps: exact
            return shown_records(read_records(path), degradation, modality, config["frame_stride"], path)

        return _stored(store, config, weights, lambda: _timed(shown), shown_from=clean)
    source = degradation.frames if "degradation" in config else clean_frames

    def run():
        return _predict(settings, modality, split, weights, [source], config, progress)[0]

    return _stored(store, config, weights, lambda: _timed(run))


def infer_views(
    cfg: DictConfig | Mapping[str, Any] | Settings,
    modality: str,
    split: str,
    weights: Artifact,
    store: ArtifactStore,
    degradations: Sequence[Degradation],
    *,
    subsample: int = 1,
    progress: bool = True,
) -> list[Artifact]:
    """:func:`infer_stream` of each of ``degradations`` (module docs): the per-frame ones that touch
    ``modality`` and are not built yet in one pass over the split, the others one by one."""
    settings = parse_settings(cfg)
    _check_heads(weights)
    upstream = {"weights": weights.key}
    configs = {
        d: records_config(settings, modality, split, d, subsample) for d in dict.fromkeys(degradations)
    }
    out, pending = {}, []
    for d, config in configs.items():
        if not (d.per_frame and "degradation" in config):  # clean or temporal: one by one
            out[d] = infer_stream(
                settings,
                modality,
                split,
                weights,
                store,
                degradation=d,
                subsample=subsample,
                progress=progress,
            )
        elif (found := store.find(RECORDS_STAGE, artifact_key(RECORDS_STAGE, config, upstream))) is not None:
            out[d] = found
        else:
            pending.append(d)

    @functools.cache
    def one_pass():  # run when the first pending artifact is built (never on a read-only store)
        sources = [d.frames for d in pending]
        records, seconds = _timed(
            lambda: _predict(settings, modality, split, weights, sources, configs[pending[0]], progress)
        )
        return dict(zip(pending, records, strict=True)), seconds / len(pending)

    for d in pending:
        out[d] = _stored(store, configs[d], weights, lambda d=d: (one_pass()[0][d], one_pass()[1]))
    return [out[d] for d in degradations]
