"""Inference to records: a detector streamed over one split's frames → that stream's per-frame records.

:func:`predict_split` streams the split's frames in order (:func:`uavfuse.data.stream.iter_split_batches`:
every ``frame_stride``-th paired frame of every sequence, letterboxed full frames), runs the detector (batch
norm folded into its convolutions, :func:`uavfuse.detector.inference_copy`) in float32 under
``torch.inference_mode`` in batches, reads the selected detection of each frame
(:func:`uavfuse.detector.select_frames`; NMS IoU and max_det cannot change the top survivor) and returns the
records (schema: :mod:`uavfuse.records.schema`, validated when written). ``source`` shows the detector other
frames than the recorded ones (e.g. a corruption's, ``uavfuse.degrade``); a frame it does not deliver
(``meta["lost"]``) gets the no-detection record: the stream reports nothing there, so its opinion is vacuous.
:func:`predict_views` does the same for several sources of one stream at once, each recorded frame decoded
once for all of them.
Frames are counted on the console (:class:`uavfuse.console.Progress`: plain lines with frames/s; a bar in an
interactive process).
"""

from __future__ import annotations

import collections.abc
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from uavfuse.console import Progress
from uavfuse.data.dataset import AntiUAVDataset
from uavfuse.data.sampling import sampled_frames
from uavfuse.data.stream import FrameSource, clean_frames, iter_split_views, normalise_images
from uavfuse.detector import inference_copy, select_frames
from uavfuse.records.schema import ATTRIBUTES, BOX_COLUMNS, GT_COLUMNS, VAR_COLUMNS

if TYPE_CHECKING:
    import pandas as pd


def _attribute_columns(dataset: AntiUAVDataset, sequences: list[str]) -> dict[str, pd.Series]:
    """Per-frame attribute columns (nullable bool / string) from each sequence's attributes (or NA)."""
    import pandas as pd

    table = pd.DataFrame(
        [dataset[name].attributes or {} for name in dataset.names], index=list(dataset.names)
    ).reindex(columns=[*ATTRIBUTES, "TC_tier"])
    rows = table.loc[sequences].reset_index(drop=True)
    out = {flag: rows[flag].astype("boolean") for flag in ATTRIBUTES}
    out["TC_tier"] = rows["TC_tier"].astype("string")
    return out


def output_records(out, model: torch.nn.Module, meta: dict[str, Any], conf_thres: float):
    """The record columns (schema of :mod:`uavfuse.records.schema`, all but ``sequence`` and the attribute
    columns) of one batch (format of :mod:`uavfuse.data.stream`) from ``out``, ``model``'s output on its
    normalised images: ``{column: numpy array [B]}``, float64 for every measured value."""
    frames, box = select_frames(out, model, meta, conf_thres)
    det = frames.detected.cpu().numpy()
    f64 = {
        name: getattr(frames, name).double().cpu().numpy() for name in frames._fields if name != "detected"
    }
    exist = np.asarray(meta["gt_exist"], dtype=bool)
    gt = np.where(exist[:, None], np.asarray(meta["gt_box"], dtype=np.float64), np.nan)
    var, size = f64["var_xywh"], np.asarray(meta["orig_size"])
    return {
        "frame": np.asarray(meta["frame"], dtype=np.int64),
        "gt_exist": exist,
        **{name: gt[:, i] for i, name in enumerate(GT_COLUMNS)},
        "detected": det.astype(bool),
        **{name: box[:, i] for i, name in enumerate(BOX_COLUMNS)},
        "objectness": np.where(det, f64["objectness"], np.nan),
        "confidence": np.where(det, f64["confidence"], np.nan),
        "evidence_uav": f64["evidence"][:, 0],
        "evidence_bg": f64["evidence"][:, 1],
        "b_uav": f64["belief"][:, 0],
        "b_bg": f64["belief"][:, 1],
        "u": f64["uncertainty"],
        "sigma2": f64["sigma2"],
        **{name: var[:, i] for i, name in enumerate(VAR_COLUMNS)},
        "frame_w": size[:, 0].astype(np.int64),
        "frame_h": size[:, 1].astype(np.int64),
    }


def batch_records(model: torch.nn.Module, images: torch.Tensor, meta: dict[str, Any], conf_thres: float):
    """:func:`output_records` of ``model`` on ``images`` (normalised, on the model's device; fed channels
    last)."""
    out = model(images.contiguous(memory_format=torch.channels_last))
    return output_records(out, model, meta, conf_thres)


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
    (records,) = predict_views(
        model,
        dataset,
        modality,
        [source],
        img_size=img_size,
        frame_stride=frame_stride,
        batch_size=batch_size,
        conf_thres=conf_thres,
        device=device,
        label=label,
        progress=progress,
    )
    return records


def predict_views(
    model: torch.nn.Module,
    dataset: AntiUAVDataset,
    modality: str,
    sources: collections.abc.Sequence[FrameSource],
    *,
    img_size: tuple[int, int],
    frame_stride: int,
    batch_size: int,
    conf_thres: float,
    device: torch.device,
    label: str | None = None,
    progress: bool = True,
) -> list[pd.DataFrame]:
    """:func:`predict_split`'s records of each of ``sources``, the recorded frames decoded once for all
    of them (:func:`uavfuse.data.stream.iter_split_views`), each view's batches forwarded as that view
    alone would be (the same frames, batches and order)."""
    import pandas as pd

    model = inference_copy(model).to(device, memory_format=torch.channels_last)
    total = len(sources) * sum(int(sampled_frames(seq.num_frames, frame_stride).size) for seq in dataset)
    batches: list[list[dict[str, np.ndarray]]] = [[] for _ in sources]
    sequences: list[str] = []
    counter = Progress(label or modality, f"records {dataset.split}", total, "frames", show=progress)
    with torch.inference_mode(), counter:
        for views in iter_split_views(
            dataset,
            modality,
            img_size=img_size,
            batch_size=batch_size,
            frame_stride=frame_stride,
            sources=sources,
        ):
            for out, batch in zip(batches, views, strict=True):
                images = normalise_images(batch["images"].to(device))
                out.append(batch_records(model, images, batch["meta"], conf_thres))
                counter.advance(len(batch["meta"]["frame"]))
            sequences.extend(views[0]["meta"]["sequence"])
    attributes = _attribute_columns(dataset, sequences)
    return [
        pd.DataFrame(
            {
                "sequence": pd.array(sequences, dtype="string"),
                **{name: np.concatenate([b[name] for b in view]) for name in view[0]},
                **attributes,
            }
        )
        for view in batches
    ]
