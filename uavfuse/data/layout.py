"""On-disk layout of the Anti-UAV RGB-T release, shared by the reader and the synthetic generator.

```
<root>/attributes.csv                          optional attribute sidecar (see ``attributes``)
<root>/att/<sequence>.txt                      optional Anti-UAV410-style attribute files
<root>/{train,val,test}/<sequence>/
    infrared.mp4   visible.mp4                 videos (IR 640x512, RGB 1920x1080, ~25 fps)
    infrared.json  visible.json                labels: {"exist": [0|1, ...], "gt_rect": [[x, y, w, h], ...]}
    infrared/000001.jpg ...                    extracted-frames variant of a video (1-based, 6 digits);
    visible/000001.jpg ...                     used only where the .mp4 is absent
```

Frame index ``t`` (0-based) everywhere in uavfuse is the ``t``-th decoded frame of the video, i.e. the
file ``frame_filename(t)`` = ``f"{t + 1:06d}.jpg"`` in the extracted-frames variant.
"""

from pathlib import Path

VIDEO_EXT = ".mp4"
LABEL_EXT = ".json"
FRAME_EXT = ".jpg"
FRAME_DIGITS = 6

ATTRIBUTES_CSV = "attributes.csv"
ATT_DIR = "att"


def video_path(sequence_dir: Path, modality: str) -> Path:
    """``<sequence_dir>/<modality>.mp4``."""
    return Path(sequence_dir) / f"{modality}{VIDEO_EXT}"


def label_path(sequence_dir: Path, modality: str) -> Path:
    """``<sequence_dir>/<modality>.json``."""
    return Path(sequence_dir) / f"{modality}{LABEL_EXT}"


def frames_dir(sequence_dir: Path, modality: str) -> Path:
    """``<sequence_dir>/<modality>/``: the extracted-frames variant of that modality's video."""
    return Path(sequence_dir) / modality


def frame_filename(index: int) -> str:
    """File name of 0-based frame ``index`` in the extracted-frames variant: 0 -> ``000001.jpg``."""
    if index < 0:
        raise ValueError(f"frame index must be >= 0, got {index}")
    return f"{index + 1:0{FRAME_DIGITS}d}{FRAME_EXT}"
