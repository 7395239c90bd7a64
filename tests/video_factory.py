"""Tiny Anti-UAV-layout fixtures shared by the ``test_data_*`` tests (helpers only, no tests here).

Frame ``t`` of every fixture stream is uniform grey ``frame_value(t)`` with a pure-red (RGB) 8x8 block in
the top-left corner, so decoded frames can be identified and the channel order checked despite lossy
codecs. Videos are written with OpenCV's ``mp4v`` fourcc (works in this OpenCV build).
"""

import json
from pathlib import Path

import cv2
import numpy as np

IR_SIZE = (32, 24)  # (W, H)
RGB_SIZE = (40, 30)
SIZES = {"infrared": IR_SIZE, "visible": RGB_SIZE}
ABSENT_ENCODINGS = ([], [0, 0, 0, 0], [0])


def frame_value(t: int) -> int:
    return 10 + (11 * t) % 240


def make_frame(t: int, size: tuple[int, int]) -> np.ndarray:
    """RGB frame ``t`` of a stream of ``size`` = (W, H)."""
    width, height = size
    frame = np.full((height, width, 3), frame_value(t), dtype=np.uint8)
    frame[:8, :8] = (255, 0, 0)
    return frame


def write_video(path: Path, n: int, size: tuple[int, int], fps: float = 25.0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert writer.isOpened()
    for t in range(n):
        writer.write(cv2.cvtColor(make_frame(t, size), cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def write_frames(folder: Path, n: int, size: tuple[int, int]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for t in range(n):
        cv2.imwrite(str(folder / f"{t + 1:06d}.jpg"), cv2.cvtColor(make_frame(t, size), cv2.COLOR_RGB2BGR))
    return folder


def default_labels(n: int, size: tuple[int, int]) -> dict:
    """Every third frame absent (cycling through the three absent encodings); boxes inside the image."""
    width, height = size
    exist, rects = [], []
    for t in range(n):
        if t % 3 == 2:
            exist.append(0)
            rects.append(list(ABSENT_ENCODINGS[(t // 3) % 3]))
        else:
            exist.append(1)
            rects.append([t % width, (2 * t) % height, 3 + t, 2 + t // 2])
    return {"exist": exist, "gt_rect": rects}


def write_labels(path: Path, labels: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(labels))
    return path


def write_sequence(
    root: Path,
    split: str,
    name: str,
    n: dict | int = 6,
    form: dict | str = "mp4",
    labels: dict | None = None,
) -> dict:
    """Write ``<root>/<split>/<name>/`` with both modalities; return the labels written per modality.

    ``n`` and ``form`` ("mp4" or "frames") are per modality (a dict) or shared; ``labels`` overrides the
    default labels per modality.
    """
    seq_dir = Path(root) / split / name
    written = {}
    for modality, size in SIZES.items():
        count = n[modality] if isinstance(n, dict) else n
        kind = form[modality] if isinstance(form, dict) else form
        if kind == "mp4":
            write_video(seq_dir / f"{modality}.mp4", count, size)
        else:
            write_frames(seq_dir / modality, count, size)
        written[modality] = (labels or {}).get(modality) or default_labels(count, size)
        write_labels(seq_dir / f"{modality}.json", written[modality])
    return written


def expected_boxes(labels: dict) -> np.ndarray:
    """The boxes array the reader must return for ``labels``: NaN rows where ``exist`` is 0."""
    return np.array(
        [
            rect if flag else [np.nan] * 4
            for flag, rect in zip(labels["exist"], labels["gt_rect"], strict=True)
        ],
        dtype=np.float64,
    )
