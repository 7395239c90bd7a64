"""Anti-UAV RGB-T data: the reader, the attribute sidecar and a decoded-frame cache.

``AntiUAVDataset(root, split)`` reads ``<root>/{train,val,test}/<sequence>/{infrared,visible}.{mp4,json}``
(or extracted frames ``<modality>/000001.jpg ...``); see ``uavfuse.data.dataset`` for the conventions
(per-modality labels and pixels, paired length, validation) and ``uavfuse.data.attributes`` for the
sidecar formats. Importing this package loads NumPy and OpenCV only: ``FrameCache`` (which resizes
with the letterbox of ``uavfuse.data.letterbox``, a torch module), ``StreamDataModule`` (the
per-modality training data, ``uavfuse.data.datamodule``, which needs torch and Lightning) and
``StreamDataConfig`` (its settings, ``uavfuse.data.stream_config``, torch) are exported lazily, on first
access. The synthetic generator lives in ``uavfuse.data.synth``.
"""

from uavfuse.data.attributes import (
    ANTIUAV410_ATT_ORDER,
    ATTRIBUTE_FLAGS,
    SIDECAR_COLUMNS,
    TC_TIERS,
    read_att_file,
    read_attributes_sidecar,
    write_attributes_sidecar,
)
from uavfuse.data.dataset import (
    PAIR_MISMATCH_WARN_FRACTION,
    AntiUAVDataset,
    PairingWarning,
    Sequence,
    Track,
)
from uavfuse.data.labels import read_labels
from uavfuse.data.layout import ATT_DIR, ATTRIBUTES_CSV, frame_filename, frames_dir, label_path, video_path
from uavfuse.data.video import StreamInfo, iter_frames, probe_stream
from uavfuse.errors import DatasetError
from uavfuse.lazy import lazy_exports
from uavfuse.names import MODALITIES, SPLITS

_LAZY = {
    "FrameCache": "uavfuse.data.frame_cache",
    "StreamDataModule": "uavfuse.data.datamodule",
    "StreamDataConfig": "uavfuse.data.stream_config",
}

__getattr__ = lazy_exports(__name__, _LAZY)


__all__ = [
    "ANTIUAV410_ATT_ORDER",
    "ATTRIBUTES_CSV",
    "ATTRIBUTE_FLAGS",
    "ATT_DIR",
    "MODALITIES",
    "PAIR_MISMATCH_WARN_FRACTION",
    "SIDECAR_COLUMNS",
    "SPLITS",
    "TC_TIERS",
    "AntiUAVDataset",
    "DatasetError",
    "FrameCache",
    "PairingWarning",
    "Sequence",
    "StreamDataConfig",
    "StreamDataModule",
    "StreamInfo",
    "Track",
    "frame_filename",
    "frames_dir",
    "iter_frames",
    "label_path",
    "probe_stream",
    "read_att_file",
    "read_attributes_sidecar",
    "read_labels",
    "video_path",
    "write_attributes_sidecar",
]
