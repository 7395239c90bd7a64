"""Split-level analyses of the study beyond the per-method scalars (DESIGN.md §5 tables 2, 6, 8).

- :func:`conflict_taxonomy`: share of paired frames where both, one or neither stream detect, and the
  largest inter-stream conflict C (the study's, between the visible and infrared opinions).
- :func:`attribute_breakdown`: per attribute flag and TC tier, pooling the frames of every sequence
  carrying it — Acc (mean over those sequences), ECE, Spearman ρ(u, IoU) over fused-present frames,
  mean u. Returns None when the records carry no attribute labels.
- :func:`size_stratified_sigma2`: per stream, GT boxes of detected present frames split into three
  equal-count bins of sqrt(w·h) (the stream's own pixels); per bin the OVL of log σ̂² between successes
  (IoU ≥ 0.5) and failures, and the AUROC of σ̂² for failure.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from uavfuse.evidential import conflict
from uavfuse.metrics import auroc, overlap_coefficient, spearman_rho, top_label_calibration
from uavfuse.metrics.boxes import iou_xywh
from uavfuse.pipeline.evaluation import FAILURE_IOU, Scored, acc_per_sequence
from uavfuse.pipeline.methods import MethodOutput, stream_opinions
from uavfuse.pipeline.paired import PairedFrames
from uavfuse.pipeline.records import ATTRIBUTES

SIZE_BINS = 3


def conflict_taxonomy(paired: PairedFrames, encoding: str = "vacuous") -> dict[str, float]:
    """Shares (fractions of paired frames) both / one / neither detect, and max C over all frames."""
    detected = np.stack([s.detected for s in paired.streams.values()], axis=1).sum(axis=1)
    n_streams = len(paired.streams)
    opinions = stream_opinions(paired, encoding)
    c = conflict(opinions["visible"], opinions["infrared"]).numpy()
    return {
        "share_both": float(np.mean(detected == n_streams)),
        "share_one": float(np.mean((detected > 0) & (detected < n_streams))),
        "share_neither": float(np.mean(detected == 0)),
        "max_conflict": float(c.max()),
    }


def _subset_metrics(out, scored, paired, theta, variant, seq_mask):
    frames = seq_mask[paired.sequence_id]
    acc = acc_per_sequence(out, scored, paired, theta, variant)[seq_mask]
    projected = out.belief[frames] + out.uncertainty[frames, None] / 2
    present = scored.present[frames]
    u = out.uncertainty[frames]
    return {
        "sequences": int(seq_mask.sum()),
        "frames": int(frames.sum()),
        "acc": float(np.nanmean(acc)) if acc.size else float("nan"),
        "ece": top_label_calibration(projected, np.where(present, 0, 1)).ece,
        "rho_u_iou": spearman_rho(u[present], scored.iou[frames][present]),
        "mean_u": float(u.mean()) if u.size else float("nan"),
    }


def attribute_breakdown(
    out: MethodOutput, scored: Scored, paired: PairedFrames, theta: float, variant: str = "antiuav"
) -> pd.DataFrame | None:
    """One row per attribute flag and per TC tier (``TC:easy`` …) with the columns of
    :func:`_subset_metrics`; rows for subsets with no sequence are left out."""
    if paired.attributes is None:
        return None
    table = paired.attributes.reindex(list(paired.sequences))
    subsets = {flag: table[flag].fillna(False).to_numpy(bool) for flag in ATTRIBUTES}
    for tier in ("easy", "mid", "hard"):
        subsets[f"TC:{tier}"] = (table["TC_tier"] == tier).fillna(False).to_numpy(bool)
    rows = {
        name: _subset_metrics(out, scored, paired, theta, variant, mask)
        for name, mask in subsets.items()
        if mask.any()
    }
    return pd.DataFrame.from_dict(rows, orient="index")


def size_stratified_sigma2(paired: PairedFrames, modality: str) -> pd.DataFrame:
    """Rows = size bins (small, medium, large) of one stream: edges in px, frame count, OVL, AUROC."""
    s = paired.stream(modality)
    frames = s.detected & s.gt_exist
    iou = iou_xywh(s.box[frames], s.gt_box[frames])
    size = np.sqrt(s.gt_box[frames, 2] * s.gt_box[frames, 3])
    sigma2 = s.sigma2[frames]
    failure = iou < FAILURE_IOU
    edges = np.quantile(size, np.linspace(0, 1, SIZE_BINS + 1)) if size.size else np.zeros(SIZE_BINS + 1)
    which = np.clip(np.searchsorted(edges, size, side="right") - 1, 0, SIZE_BINS - 1)
    rows = []
    for b, name in enumerate(("small", "medium", "large")):
        m = which == b
        ok, bad = sigma2[m & ~failure], sigma2[m & failure]
        rows.append(
            {
                "bin": name,
                "size_lo": float(edges[b]),
                "size_hi": float(edges[b + 1]),
                "frames": int(m.sum()),
                "failures": int(bad.size),
                "ovl": overlap_coefficient(np.log(ok), np.log(bad)) if ok.size and bad.size else float("nan"),
                "auroc": auroc(sigma2[m], failure[m]),
            }
        )
    return pd.DataFrame(rows).set_index("bin")


def sigma2_by_outcome(paired: PairedFrames, modality: str) -> dict[str, np.ndarray]:
    """σ̂² of a stream's detected present frames split into successes and failures (for histograms)."""
    s = paired.stream(modality)
    frames = s.detected & s.gt_exist
    failure = iou_xywh(s.box[frames], s.gt_box[frames]) < FAILURE_IOU
    return {"success": s.sigma2[frames][~failure], "failure": s.sigma2[frames][failure]}
