"""Inference: a trained stream over one split → per-frame records (parquet) as an artifact.

``infer_stream`` streams the split's frames in order (:func:`uavfuse.data.stream.iter_split_batches`:
every ``data.frame_stride``-th paired frame of every sequence, on the train split, whose records only
train the gate, every ``data.frame_stride × train.gate.record_stride``-th; letterboxed full frames), runs the
detector in float32 under ``torch.inference_mode`` in batches of ``trainer.infer_batch_size``, reads
the selected detection of each frame (:func:`uavfuse.stages.baseline.detect_frames`, confidence
threshold ``model.conf_thres``; NMS IoU and max_det cannot change the top survivor) and writes one
``records.parquet`` (schema: :mod:`uavfuse.pipeline.records`). A tqdm bar counts frames.

Artifact key: stage ``records``, config = dataset root, modality, input size, frame stride, split and
confidence threshold; upstream = the weights artifact. The weights must come from a network with both
heads (the evidential stage), since a record needs an opinion and a variance.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from omegaconf import DictConfig
from tqdm.auto import tqdm

from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.sampling import sampled_frames
from uavfuse.data.stream import iter_split_batches, resolve_img_size
from uavfuse.errors import ConfigError
from uavfuse.pipeline.artifacts import Artifact, ArtifactStore
from uavfuse.pipeline.records import ATTRIBUTES, RECORDS_FILE, write_records
from uavfuse.pipeline.train import Settings, load_stage_model, parse_settings
from uavfuse.stages.baseline import detect_frames

RECORDS_STAGE = "records"


def inference_device(accelerator: str) -> torch.device:
    """``trainer.accelerator`` → torch device: cpu, or cuda for gpu / cuda / auto with CUDA present."""
    if accelerator == "cpu":
        return torch.device("cpu")
    if accelerator in ("gpu", "cuda", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    raise ConfigError(f"trainer.accelerator {accelerator!r} is not supported for inference (cpu, gpu, auto)")


def records_config(settings: Settings, modality: str, split: str) -> dict[str, Any]:
    """What a records artifact depends on besides its weights (the artifact key's config)."""
    data = settings.data
    return {
        "root": str(Path(data.root).expanduser().resolve()),
        "modality": modality,
        "img_size": list(resolve_img_size(modality, data.img_size)),
        "frame_stride": data.frame_stride * (settings.train.gate.record_stride if split == "train" else 1),
        "split": split,
        "conf_thres": settings.model.conf_thres,
    }


def _attribute_columns(dataset: AntiUAVDataset, sequences: list[str]) -> dict[str, pd.Series]:
    """Per-frame attribute columns (nullable bool / string) from each sequence's attributes (or NA)."""
    table = pd.DataFrame(
        [dataset[name].attributes or {} for name in dataset.names], index=list(dataset.names)
    ).reindex(columns=[*ATTRIBUTES, "TC_tier"])
    rows = table.loc[sequences].reset_index(drop=True)
    out = {flag: rows[flag].astype("boolean") for flag in ATTRIBUTES}
    out["TC_tier"] = rows["TC_tier"].astype("string")
    return out


def predict_split(
    model: torch.nn.Module,
    dataset: AntiUAVDataset,
    modality: str,
    *,
    img_size: tuple[int, int],
    frame_stride: int,
    batch_size: int,
    conf_thres: float,
    device: torch.device,
) -> pd.DataFrame:
    """Records (schema of :mod:`uavfuse.pipeline.records`, not yet validated) of every streamed frame."""
    model = model.to(device, memory_format=torch.channels_last).eval()
    total = sum(int(sampled_frames(seq.num_frames, frame_stride).size) for seq in dataset)
    columns: dict[str, list[np.ndarray]] = {}
    sequences: list[str] = []

    def add(name: str, value: Any) -> None:
        columns.setdefault(name, []).append(np.asarray(value))

    bar = tqdm(total=total, desc=f"infer {dataset.split}/{modality}", unit="frame", disable=None)
    with torch.inference_mode(), bar:
        for batch in iter_split_batches(
            dataset, modality, img_size=img_size, batch_size=batch_size, frame_stride=frame_stride
        ):
            meta = batch["meta"]
            frames, box = detect_frames(model, batch["images"].to(device), meta, conf_thres)
            det = frames.detected.cpu().numpy()
            f64 = {
                name: getattr(frames, name).double().cpu().numpy()
                for name in frames._fields
                if name != "detected"
            }
            sequences.extend(meta["sequence"])
            add("frame", meta["frame"])
            add("gt_exist", meta["gt_exist"])
            add("gt_box", meta["gt_box"])
            add("detected", det)
            add("box", box)
            add("objectness", np.where(det, f64["objectness"], np.nan))
            add("confidence", np.where(det, f64["confidence"], np.nan))
            add("evidence", f64["evidence"])
            add("belief", f64["belief"])
            add("u", f64["uncertainty"])
            add("sigma2", f64["sigma2"])
            add("var", f64["var_xywh"])
            add("orig_size", meta["orig_size"])
            bar.update(len(det))
    cat = {name: np.concatenate(parts) for name, parts in columns.items()}
    gt, box, var, size = cat["gt_box"], cat["box"], cat["var"], cat["orig_size"]
    gt = np.where(cat["gt_exist"][:, None], gt, np.nan)
    frame = {
        "sequence": pd.array(sequences, dtype="string"),
        "frame": cat["frame"].astype(np.int64),
        "gt_exist": cat["gt_exist"].astype(bool),
        "gt_x": gt[:, 0],
        "gt_y": gt[:, 1],
        "gt_w": gt[:, 2],
        "gt_h": gt[:, 3],
        "detected": cat["detected"].astype(bool),
        "box_x": box[:, 0],
        "box_y": box[:, 1],
        "box_w": box[:, 2],
        "box_h": box[:, 3],
        "objectness": cat["objectness"],
        "confidence": cat["confidence"],
        "evidence_uav": cat["evidence"][:, 0],
        "evidence_bg": cat["evidence"][:, 1],
        "b_uav": cat["belief"][:, 0],
        "b_bg": cat["belief"][:, 1],
        "u": cat["u"],
        "sigma2": cat["sigma2"],
        "var_x": var[:, 0],
        "var_y": var[:, 1],
        "var_w": var[:, 2],
        "var_h": var[:, 3],
        "frame_w": size[:, 0].astype(np.int64),
        "frame_h": size[:, 1].astype(np.int64),
        **_attribute_columns(dataset, sequences),
    }
    return pd.DataFrame(frame)


def infer_stream(
    cfg: DictConfig | Mapping[str, Any],
    modality: str,
    split: str,
    weights: Artifact,
    store: ArtifactStore,
) -> Artifact:
    """Records of ``modality`` on ``split`` from the detector in ``weights`` (an evidential-stage artifact),
    built once per (config, weights) and reused. Payload ``records.parquet``; meta ``result``:
    ``modality``, ``split``, ``frames``, ``weights_stage``, ``seconds``, ``frames_per_s``."""
    settings = parse_settings(cfg)
    config = records_config(settings, modality, split)
    model_cfg = weights.meta["result"].get("model", {})
    if not (model_cfg.get("gaussian") and model_cfg.get("evidential")):
        raise ConfigError(
            f"{weights.path}: records need a detector with Gaussian and evidential heads "
            f"(an evidential-stage artifact), got stage {weights.stage!r}"
        )

    def build(workdir: Path) -> dict[str, Any]:
        started = time.perf_counter()
        dataset = AntiUAVDataset(Path(config["root"]), split)
        records = predict_split(
            load_stage_model(weights),
            dataset,
            modality,
            img_size=tuple(config["img_size"]),
            frame_stride=config["frame_stride"],
            batch_size=settings.trainer.infer_batch_size,
            conf_thres=config["conf_thres"],
            device=inference_device(settings.trainer.accelerator),
        )
        write_records(records, workdir / RECORDS_FILE)
        seconds = time.perf_counter() - started
        return {
            "modality": modality,
            "split": split,
            "frames": len(records),
            "weights_stage": weights.stage,
            "seconds": seconds,
            "frames_per_s": len(records) / seconds if seconds > 0 else None,
        }

    artifact, _ = store.get_or_build(RECORDS_STAGE, config, build, upstream={"weights": weights.key})
    return artifact
