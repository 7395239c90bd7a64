"""Split-level analyses of the study beyond the per-method scalars (DESIGN.md §5 tables 2, 6, 8).

- :func:`conflict_taxonomy`: share of paired frames where both, one or neither stream detect, and the
  largest inter-stream conflict C (the study's, between the visible and infrared opinions entering
  fusion) over all frames and over each situation's frames (0 for a situation with no frame).
- :func:`attribute_breakdown`: per attribute flag, TC tier and ``ALL`` (every sequence), pooling the
  frames of every sequence carrying it — Acc (mean over those sequences), ECE, Spearman ρ(u, IoU)
  over present frames, mean u, and the number of sequences. None when the records carry no
  attribute labels.
- :func:`size_stratified_sigma2` (the study's appendix): a stream's detected frames with 0 < IoU, split
  into three equal-count bins of the normalised predicted box area w·h / (frame w·h); success =
  IoU ≥ 0.5, failure = 0 < IoU < 0.5; per bin the mean σ̂² of successes and of failures, the OVL of
  log σ̂² between them and the AUROC of σ̂² for failure.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from uavfuse.evaluation.scoring import FAILURE_IOU, Scored, acc_per_sequence, belief_calibration
from uavfuse.evidential import conflict
from uavfuse.fusion.methods import MethodOutput, stream_opinions
from uavfuse.metrics import auroc, overlap_coefficient, spearman_rho
from uavfuse.metrics.boxes import iou_xywh
from uavfuse.records.paired import PairedFrames
from uavfuse.records.schema import ATTRIBUTES, TC_TIERS

SIZE_BINS = ("small", "medium", "large")
ALL_SEQUENCES = "ALL"


def conflict_taxonomy(paired: PairedFrames, encoding: str = "vacuous") -> dict[str, float]:
    """Shares (fractions of paired frames) both / one / neither detect; max C over all frames
    (``max_conflict``) and over each situation's frames (``max_conflict_<situation>``)."""
    detected = np.stack([s.detected for s in paired.streams.values()], axis=1).sum(axis=1)
    n_streams = len(paired.streams)
    opinions = stream_opinions(paired, encoding)
    c = conflict(opinions["visible"], opinions["infrared"]).numpy()
    situations = {
        "both": detected == n_streams,
        "one": (detected > 0) & (detected < n_streams),
        "neither": detected == 0,
    }
    out = {f"share_{name}": float(np.mean(mask)) for name, mask in situations.items()}
    out["max_conflict"] = float(c.max())
    out.update({f"max_conflict_{k}": float(c[m].max()) if m.any() else 0.0 for k, m in situations.items()})
    return out


def _subset_metrics(out, scored, paired, theta, variant, seq_mask):
    frames = seq_mask[paired.sequence_id]
    acc = acc_per_sequence(out, scored, paired, theta, variant)[seq_mask]
    present = scored.present[frames]
    u = out.uncertainty[frames]
    return {
        "sequences": int(seq_mask.sum()),
        "frames": int(frames.sum()),
        "acc": float(np.nanmean(acc)) if acc.size else float("nan"),
        "ece": belief_calibration(out, scored.present, frames).ece,
        "rho_u_iou": spearman_rho(u[present], scored.iou[frames][present]),
        "mean_u": float(u.mean()) if u.size else float("nan"),
    }


def attribute_breakdown(
    out: MethodOutput, scored: Scored, paired: PairedFrames, theta: float, variant: str = "antiuav"
) -> pd.DataFrame | None:
    """One row for ``ALL``, per attribute flag and per TC tier (``TC:easy`` …) with the columns of
    :func:`_subset_metrics`; rows for subsets with no sequence are left out."""
    if paired.attributes is None:
        return None
    table = paired.attributes.reindex(list(paired.sequences))
    subsets = {ALL_SEQUENCES: np.ones(len(table), bool)}
    subsets.update({flag: table[flag].fillna(False).to_numpy(bool) for flag in ATTRIBUTES})
    for tier in TC_TIERS:
        subsets[f"TC:{tier}"] = (table["TC_tier"] == tier).fillna(False).to_numpy(bool)
    rows = {
        name: _subset_metrics(out, scored, paired, theta, variant, mask)
        for name, mask in subsets.items()
        if mask.any()
    }
    return pd.DataFrame.from_dict(rows, orient="index")


def _localised(paired: PairedFrames, modality: str):
    """A stream's detected present frames with IoU > 0: (IoU, σ̂², normalised predicted area)."""
    s = paired.stream(modality)
    frames = np.flatnonzero(s.detected & s.gt_exist)
    iou = iou_xywh(s.box[frames], s.gt_box[frames])
    keep = frames[iou > 0]
    area = s.box[keep, 2] * s.box[keep, 3] / s.frame_area[keep]
    return iou[iou > 0], s.sigma2[keep], area


def size_stratified_sigma2(paired: PairedFrames, modality: str) -> pd.DataFrame:
    """Rows = size bins (small, medium, large) of one stream: area edges (fraction of the frame),
    success and failure counts, mean σ̂² of each, OVL of log σ̂², AUROC of σ̂² for failure."""
    iou, sigma2, area = _localised(paired, modality)
    failure = iou < FAILURE_IOU
    edges = np.quantile(area, np.linspace(0, 1, len(SIZE_BINS) + 1)) if area.size else np.zeros(4)
    which = np.clip(np.searchsorted(edges, area, side="right") - 1, 0, len(SIZE_BINS) - 1)
    rows = []
    for b, name in enumerate(SIZE_BINS):
        m = which == b
        ok, bad = sigma2[m & ~failure], sigma2[m & failure]
        rows.append(
            {
                "bin": name,
                "size_lo": float(edges[b]),
                "size_hi": float(edges[b + 1]),
                "frames": int(m.sum()),
                "successes": int(ok.size),
                "failures": int(bad.size),
                "sigma2_success": float(ok.mean()) if ok.size else float("nan"),
                "sigma2_failure": float(bad.mean()) if bad.size else float("nan"),
                "ovl": overlap_coefficient(np.log(ok), np.log(bad)) if ok.size and bad.size else float("nan"),
                "auroc": auroc(sigma2[m], failure[m]),
            }
        )
    return pd.DataFrame(rows).set_index("bin")


def sigma2_by_outcome(paired: PairedFrames, modality: str) -> dict[str, np.ndarray]:
    """σ̂² of a stream's detected present frames split into successes (IoU ≥ 0.5) and failures
    (0 < IoU < 0.5), for histograms."""
    iou, sigma2, _ = _localised(paired, modality)
    failure = iou < FAILURE_IOU
    return {"success": sigma2[~failure], "failure": sigma2[failure]}
