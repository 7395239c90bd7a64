"""Ground truth of one modality from what is rendered, and the per-sequence attribute flags.

Per frame the sprite's coverage is rasterised (``sprite.rasterize``) at its projected position and
size; with ``M`` its total coverage, ``M_in`` the part inside the image and ``M_vis`` the part inside
the image not hidden by occluders (weighted by ``1 - occluder coverage``):

- ``exist = M_vis >= presence.min_visible_frac * M`` and at least one pixel reaches ``box_alpha``;
- ``box`` = integer ``[x, y, w, h]`` spanning the pixels whose visible coverage reaches
  ``presence.box_alpha`` (top-left origin, the pixel-extent convention of ``geometry``), so it always
  lies inside the image;
- an absent frame is out of view (``REASON_OV``) when ``M_in < min_visible_frac * M``, else occluded
  (``REASON_OC``).

Attribute flags (``measure_attributes``): TC, LI, LR are the imaging conditions applied; FM = in some
modality the sprite centre moves at least ``fm_speed`` x image diagonal between two consecutive present
frames; SV = in some modality max / min sprite span over present frames >= ``sv_ratio``; OV / OC = some
modality has an absent frame of that reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uavfuse.data.synth.config import SynthConfig
from uavfuse.data.synth.geometry import Camera
from uavfuse.data.synth.sprite import rasterize
from uavfuse.data.synth.trajectory import Trajectory

REASON_PRESENT, REASON_OV, REASON_OC = 0, 1, 2


@dataclass(frozen=True)
class ModalityLabels:
    """Labels of one modality over ``T`` frames, as generated (before any file round trip).

    ``exist`` bool[T]; ``boxes`` float64[T, 4] ``[x, y, w, h]`` (NaN where absent); ``gt_rect`` the JSON
    list as written (``[]`` or ``[0, 0, 0, 0]`` where absent); ``reason`` int8[T] (``REASON_*``);
    ``center`` float64[T, 2] projected sprite centre (continuous px); ``span`` float64[T] sprite span
    (px); ``visible_frac`` float64[T] = ``M_vis / M``; ``frame_size`` = (W, H).
    """

    exist: np.ndarray
    boxes: np.ndarray
    gt_rect: list
    reason: np.ndarray
    center: np.ndarray
    span: np.ndarray
    visible_frac: np.ndarray
    frame_size: tuple[int, int]

    def to_json(self) -> dict:
        """The Anti-UAV label file content ``{"exist": [...], "gt_rect": [...]}``."""
        return {"exist": [int(e) for e in self.exist], "gt_rect": self.gt_rect}


def modality_labels(
    cfg: SynthConfig, traj: Trajectory, cam: Camera, occluder: np.ndarray | None, rng: np.random.Generator
) -> ModalityLabels:
    """Labels of ``traj`` in camera ``cam``; ``occluder``: float32[H, W] coverage or None; ``rng``
    picks which absent frames are written ``[0, 0, 0, 0]``."""
    p = cfg.presence
    n = traj.center.shape[0]
    center = cam.to_px(traj.center)
    span = traj.span * cam.f
    exist = np.zeros(n, dtype=bool)
    boxes = np.full((n, 4), np.nan)
    reason = np.zeros(n, dtype=np.int8)
    visible_frac = np.zeros(n)
    for t in range(n):
        patch = rasterize(
            tuple(center[t]), float(span[t]), float(traj.yaw[t]), traj.shape, None, cfg.target.rotor_alpha
        )
        cov = patch.coverage
        total = float(cov.sum())
        x0, y0 = patch.x0, patch.y0
        h, w = cov.shape
        xa, xb, ya, yb = max(x0, 0), min(x0 + w, cam.width), max(y0, 0), min(y0 + h, cam.height)
        if xa >= xb or ya >= yb or total <= 0:
            reason[t] = REASON_OV
            continue
        inside = cov[ya - y0 : yb - y0, xa - x0 : xb - x0]
        visible = inside if occluder is None else inside * (1.0 - occluder[ya:yb, xa:xb])
        visible_frac[t] = float(visible.sum()) / total
        rows = np.flatnonzero((visible >= p.box_alpha).any(axis=1))
        cols = np.flatnonzero((visible >= p.box_alpha).any(axis=0))
        if visible_frac[t] >= p.min_visible_frac and rows.size:
            exist[t] = True
            boxes[t] = [xa + cols[0], ya + rows[0], cols[-1] - cols[0] + 1, rows[-1] - rows[0] + 1]
        elif float(inside.sum()) < p.min_visible_frac * total:
            reason[t] = REASON_OV
        else:
            reason[t] = REASON_OC
    zero_rect = rng.random(n) < p.zero_rect_share
    gt_rect = [
        [int(v) for v in boxes[t]] if exist[t] else ([0, 0, 0, 0] if zero_rect[t] else []) for t in range(n)
    ]
    return ModalityLabels(exist, boxes, gt_rect, reason, center, span, visible_frac, (cam.width, cam.height))


def max_speed(labels: ModalityLabels) -> float:
    """Largest centre displacement between consecutive present frames / image diagonal (0 if none)."""
    both = labels.exist[1:] & labels.exist[:-1]
    if not both.any():
        return 0.0
    step = np.hypot(*np.diff(labels.center, axis=0)[both].T)
    return float(step.max() / np.hypot(*labels.frame_size))


def span_ratio(labels: ModalityLabels) -> float:
    """Max / min sprite span over present frames (1 if fewer than one present frame)."""
    spans = labels.span[labels.exist]
    return float(spans.max() / spans.min()) if spans.size else 1.0


def measure_attributes(
    cfg: SynthConfig, labels: dict[str, ModalityLabels], tc_tier: str | None, li: bool, lr: bool
) -> dict:
    """Sidecar row ``{"TC": bool, ..., "OC": bool, "TC_tier": str | None}`` of one sequence."""
    a = cfg.attributes
    reasons = np.concatenate([lab.reason for lab in labels.values()])
    return {
        "TC": tc_tier is not None,
        "FM": any(max_speed(lab) >= a.fm_speed for lab in labels.values()),
        "SV": any(span_ratio(lab) >= a.sv_ratio for lab in labels.values()),
        "LI": bool(li),
        "LR": bool(lr),
        "OV": bool((reasons == REASON_OV).any()),
        "OC": bool((reasons == REASON_OC).any()),
        "TC_tier": tc_tier,
    }
