"""The frames of ``annotated.mp4``: every stream's view side by side under a header line (OpenCV drawing).

Views are scaled to a common height (:data:`VIEW_HEIGHT` px, at most the tallest stream's), visible
first. Each view shows its own detection box (the stream's own, whether or not it was selected) and a
line with b_uav, u and σ̂² of that stream. The view whose box dynamic modality selection chose is framed:
green when the gate reported the drone, orange when the gate held it back. The header line shows the
method, the fused belief b = (uav, bg), u, the conflict C between the streams, the state (detect-track)
and the decision.
Drawing is done in BGR, OpenCV's order for writing video.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from uavfuse.names import SHORT_NAMES

VIEW_HEIGHT = 360
HEADER = 30
FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE, BLACK = (255, 255, 255), (0, 0, 0)
BOX = (0, 215, 255)  # yellow (BGR)
REPORTED, HELD_BACK = (60, 200, 60), (0, 140, 255)


@dataclass(frozen=True)
class StreamView:
    """One stream on one frame: its frame (H×W×3 uint8 RGB), its own box ``[x, y, w, h]`` in its pixels
    (None when it detected nothing), b_uav, u and σ̂² (+inf when nothing detected)."""

    frame: np.ndarray
    box: np.ndarray | None
    b_uav: float
    u: float
    sigma2: float


@dataclass(frozen=True)
class FusedView:
    """The frame's decision: method text, fused b (uav, bg) and u, conflict C (NaN: one stream), the
    selected stream (None: none detected), whether the box was reported and, with detect-track, the
    state (DETECT / TRACK) that decided it."""

    method: str
    b_uav: float
    b_bg: float
    u: float
    conflict: float
    selected: str | None
    emitted: bool
    state: str | None = None


def canvas_size(frame_sizes: Mapping[str, tuple[int, int]]) -> tuple[int, int]:
    """(W, H) of the annotated frames for streams of these ``(W, H)`` sizes (even, for video codecs)."""
    height = min(VIEW_HEIGHT, max(h for _, h in frame_sizes.values()))
    width = sum(round(w * height / h) for w, h in frame_sizes.values())
    return width + width % 2, height + HEADER + (height + HEADER) % 2


def _text(image: np.ndarray, text: str, origin: tuple[int, int], scale: float = 0.45) -> None:
    cv2.putText(image, text, origin, FONT, scale, BLACK, 3, cv2.LINE_AA)
    cv2.putText(image, text, origin, FONT, scale, WHITE, 1, cv2.LINE_AA)


def _view(view: StreamView, modality: str, height: int, frame_colour: tuple[int, int, int] | None):
    h, w = view.frame.shape[:2]
    scale = height / h
    image = cv2.resize(cv2.cvtColor(view.frame, cv2.COLOR_RGB2BGR), (round(w * scale), height))
    name = SHORT_NAMES.get(modality, modality)
    if view.box is not None:
        x, y, bw, bh = (float(v) * scale for v in view.box)
        cv2.rectangle(image, (round(x), round(y)), (round(x + bw), round(y + bh)), BOX, 2)
        line = f"{name}  b_uav {view.b_uav:.2f}  u {view.u:.2f}  s2 {view.sigma2:.2g}"
    else:
        line = f"{name}  no detection (u 1)"
    _text(image, line, (6, height - 8))
    if frame_colour is not None:
        cv2.rectangle(image, (1, 1), (image.shape[1] - 2, height - 2), frame_colour, 3)
    return image


def annotate(views: Mapping[str, StreamView], fused: FusedView, size: tuple[int, int]) -> np.ndarray:
    """The annotated BGR frame of ``size`` (W, H) (:func:`canvas_size`) for one paired frame."""
    width, height = size
    canvas = np.zeros((height, width, 3), dtype=np.uint8)
    view_height = height - HEADER
    colour = REPORTED if fused.emitted else HELD_BACK
    left = 0
    for modality, view in views.items():
        image = _view(view, modality, view_height, colour if modality == fused.selected else None)
        image = image[:, : width - left]
        canvas[HEADER : HEADER + view_height, left : left + image.shape[1]] = image
        left += image.shape[1]
    decision = "REPORTED" if fused.emitted else "absent"
    c = "" if np.isnan(fused.conflict) else f"  C {fused.conflict:.2f}"
    selected = SHORT_NAMES.get(fused.selected, fused.selected)
    source = f" from {selected}" if fused.emitted and fused.selected else ""
    if fused.state is not None:
        decision = f"{fused.state}: {decision}"
    header = (
        f"{fused.method}  b ({fused.b_uav:.2f}, {fused.b_bg:.2f})  u {fused.u:.2f}{c}  {decision}{source}"
    )
    _text(canvas, header, (8, HEADER - 10), 0.55)
    return canvas
