"""Inference to records: a detector streamed over one split's frames → that stream's per-frame records.

:func:`predict_split` streams the split's frames in order (:func:`uavfuse.data.stream.iter_split_batches`:
every ``frame_stride``-th paired frame of every sequence, letterboxed full frames), runs the detector (batch
norm folded into its convolutions, :func:`uavfuse.detector.inference_copy`) in float32 under
``torch.inference_mode`` in batches, reads the selected detection of each frame
(:func:`uavfuse.detector.detect_frames`; NMS IoU and max_det cannot change the top survivor) and returns the
records (schema: :mod:`uavfuse.records.schema`, validated when written). ``source`` shows the detector other
frames than the recorded ones (e.g. a corruption's, ``uavfuse.degrade``); a frame it does not deliver
(``meta["lost"]``) gets the no-detection record: the stream reports nothing there, so its opinion is vacuous.
Frames are counted on the console (:class:`uavfuse.console.Progress`: plain lines with frames/s; a bar in an
interactive process).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
import torch

from uavfuse.console import Progress
from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.sampling import sampled_frames
from uavfuse.data.stream import FrameSource, clean_frames, iter_split_batches, normalise_images
from uavfuse.detector import detect_frames, inference_copy
from uavfuse.records.schema import ATTRIBUTES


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
    label: str | None = None,
    source: FrameSource = clean_frames,
    progress: bool = True,
) -> pd.DataFrame:
    """Records (schema of :mod:`uavfuse.records.schema`, not yet validated) of every streamed frame
    of ``source`` (module docs); ``label`` names the stream in the console lines (default: ``modality``),
    ``progress`` False prints none."""
    model = inference_copy(model).to(device, memory_format=torch.channels_last)
    total = sum(int(sampled_frames(seq.num_frames, frame_stride).size) for seq in dataset)
    columns: dict[str, list[np.ndarray]] = {}
    sequences: list[str] = []

    def add(name: str, value: Any) -> None:
        columns.setdefault(name, []).append(np.asarray(value))

    counter = Progress(label or modality, f"records {dataset.split}", total, "frames", show=progress)
    with torch.inference_mode(), counter:
        for batch in iter_split_batches(
            dataset,
            modality,
            img_size=img_size,
            batch_size=batch_size,
            frame_stride=frame_stride,
            source=source,
        ):
            meta = batch["meta"]
            images = normalise_images(batch["images"].to(device))
            frames, box = detect_frames(model, images, meta, conf_thres)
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
            counter.advance(len(det))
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
