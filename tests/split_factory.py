"""A hand-made split in the Anti-UAV layout (extracted frames, both modalities, an attribute sidecar),
shared by the training and inference tests: train 2 sequences of 16 frames, val and test one of 8;
every 5th frame absent; boxes 5-11 × 4-9 px on 64×48 (IR) and 80×60 (RGB) frames."""

import json
from pathlib import Path

import cv2
import numpy as np

from uavfuse.data import write_attributes_sidecar

SIZES = {"infrared": (64, 48), "visible": (80, 60)}  # (W, H)
SPLITS = {"train": {"seq_a": 16, "seq_b": 16}, "val": {"seq_c": 8}, "test": {"seq_d": 8}}


def label_of(t: int, size: tuple[int, int], offset: int) -> tuple[bool, list[float]]:
    width, height = size
    if t % 5 == 4:
        return False, []
    w, h = 5 + (t + offset) % 7, 4 + (2 * t + offset) % 6
    x = 3 + (7 * t + offset) % (width - w - 6)
    y = 2 + (5 * t + offset) % (height - h - 4)
    return True, [float(x), float(y), float(w), float(h)]


def write_tiny_split(root: Path) -> Path:
    """Write the tiny dataset (module docs) with an attribute sidecar for the train sequences."""
    rng = np.random.default_rng(0)
    for split, lengths in SPLITS.items():
        for offset, (name, n) in enumerate(lengths.items()):
            for modality, size in SIZES.items():
                folder = root / split / name / modality
                folder.mkdir(parents=True)
                labels = [label_of(t, size, offset) for t in range(n)]
                for t, (exist, rect) in enumerate(labels):
                    img = rng.integers(0, 60, size=(size[1], size[0], 3), dtype=np.uint8)
                    if exist:
                        x, y, w, h = (int(v) for v in rect)
                        img[y : y + h, x : x + w] = 230
                    cv2.imwrite(str(folder / f"{t + 1:06d}.jpg"), img)
                payload = {"exist": [int(e) for e, _ in labels], "gt_rect": [r for _, r in labels]}
                (folder.parent / f"{modality}.json").write_text(json.dumps(payload))
    flags = {"TC": 1, "FM": 0, "SV": 1, "LI": 0, "LR": 1, "OV": 0, "OC": 0, "TC_tier": "mid"}
    write_attributes_sidecar(
        root / "attributes.csv", {"seq_a": flags, "seq_b": {**flags, "TC": 0, "TC_tier": None}}
    )
    return root
