"""Hand-made Anti-UAV-layout fixture for the ``test_datamodule_*`` tests (helpers only, no tests here).

Every frame is dark grey (40) with the labelled box filled white (255), so the position of the target
in any decoded, letterboxed or augmented image can be checked against the targets. Boxes are integer
and move per frame; frames ``t % 5 == 4`` are absent (nothing drawn); frame 1 of every sequence has a
box half outside the left border (kept after clipping: 50 % of it is visible).
"""

import json
from pathlib import Path

import cv2
import numpy as np
import torch

BACKGROUND = 40
SIZES = {"infrared": (80, 64), "visible": (96, 54)}  # (W, H)
SPLIT_LENGTHS = {"train": {"seq_a": 12, "seq_b": 7}, "val": {"seq_c": 9}}


def label_of(t: int, size: tuple[int, int]) -> tuple[bool, list[float]]:
    """(exist, [x, y, w, h]) of frame t of a stream of ``size`` = (W, H)."""
    width, height = size
    if t % 5 == 4:
        return False, [0.0, 0.0, 0.0, 0.0]
    w, h = width // 6, height // 6
    if t == 1:
        return True, [float(-w // 2), float(height // 3), float(w), float(h)]
    x = 4 + (5 * t) % (width - w - 8)
    y = 3 + (3 * t) % (height - h - 6)
    return True, [float(x), float(y), float(w), float(h)]


def frame_of(t: int, size: tuple[int, int]) -> np.ndarray:
    """RGB uint8 frame t: background with the visible part of the labelled box white."""
    width, height = size
    img = np.full((height, width, 3), BACKGROUND, dtype=np.uint8)
    exist, (x, y, w, h) = label_of(t, size)
    if exist:
        img[int(max(y, 0)) : int(y + h), int(max(x, 0)) : int(x + w)] = 255
    return img


def write_dataset(root: Path) -> Path:
    """Write train (seq_a: 12 frames, seq_b: 7) and val (seq_c: 9) with mp4 videos; return ``root``."""
    for split, lengths in SPLIT_LENGTHS.items():
        for name, n in lengths.items():
            folder = root / split / name
            folder.mkdir(parents=True)
            for modality, size in SIZES.items():
                writer = cv2.VideoWriter(
                    str(folder / f"{modality}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25, size
                )
                assert writer.isOpened()
                labels = [label_of(t, size) for t in range(n)]
                for t in range(n):
                    writer.write(cv2.cvtColor(frame_of(t, size), cv2.COLOR_RGB2BGR))
                writer.release()
                payload = {
                    "exist": [int(e) for e, _ in labels],
                    "gt_rect": [rect if e else [] for e, rect in labels],
                }
                (folder / f"{modality}.json").write_text(json.dumps(payload))
    return root


def to_pixels(images) -> np.ndarray:
    """A loader's uint8 [B, 3, H, W] image tensor → float64 [B, H, W, 3] (0..255)."""
    assert images.dtype == torch.uint8
    return images.numpy().astype(np.float64).transpose(0, 2, 3, 1)


def check_target_pixels(image: np.ndarray, box_xywh: np.ndarray, tol: float = 1.5) -> None:
    """``image`` [H, W, 3] (0..255) shows the drone where the centre-format box says: no bright pixel
    more than ``tol`` outside the box (lossy video blurs edges), some bright pixel in it, and all pixels
    more than ``tol`` inside it bright."""
    cx, cy, w, h = box_xywh
    x1, y1, x2, y2 = cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2
    gy, gx = np.mgrid[: image.shape[0], : image.shape[1]] + 0.5
    bright = image.mean(axis=-1) > 150
    inside = (gx > x1 + tol) & (gx < x2 - tol) & (gy > y1 + tol) & (gy < y2 - tol)
    outside = (gx < x1 - tol) | (gx > x2 + tol) | (gy < y1 - tol) | (gy > y2 + tol)
    assert bright[~outside].any()
    assert bright[inside].all()
    assert not bright[outside].any()
