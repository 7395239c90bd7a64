"""Reader for the Anti-UAV RGB-T layout (the public release and our synthetic stand-in).

``AntiUAVDataset(root, split)`` lists the sequences of ``<root>/<split>/`` sorted by name; a sequence
folder is a sub-folder holding at least one of ``infrared.json`` / ``visible.json`` (hidden folders are
skipped, any other sub-folder is an error). Per sequence and modality the stream is ``<modality>.mp4``
or, where that file is absent, the extracted-frames folder ``<modality>/000001.jpg ...``.

Conventions (the README section "Reading Anti-UAV data" says the same):

- Labels are per modality, in that modality's own pixels (the cameras are not registered):
  ``track.exist`` bool[T], ``track.boxes`` float64[T, 4] ``[x, y, w, h]``, top-left origin, NaN rows
  where absent (absence is decided by ``exist`` alone). ``track.frame_size`` = ``(W, H)`` from the
  video header (or the first JPEG). The arrays are read-only: they are cached and shared.
- A track's label count must equal its own video's frame count exactly (else ``DatasetError`` naming
  both numbers and files). The two modalities may differ: each track keeps its own length, paired
  index ``t`` means frame ``t`` of both streams, and ``seq.num_frames`` = the shorter length. A
  difference above ``PAIR_MISMATCH_WARN_FRACTION`` (5 %) of the longer stream is not an error (the
  release's labels stay consistent per modality) but warns with ``PairingWarning``, since frame ``t``
  of both streams may then not show the same instant; ``warnings.simplefilter("error", PairingWarning)``
  makes it fatal.
- Labels and video headers are read and validated when a track is first requested and cached on the
  sequence; ``ds.validate()`` does that for every sequence (labels, headers, pairing, attributes; no
  frame decoding) and raises on the first problem. ``seq.frames(...)`` decodes lazily.
- ``seq.attributes``: see ``uavfuse.data.attributes`` (sidecar CSV, else ``att/<sequence>.txt``, else
  None).

Objects hold paths and parsed arrays only, never an open file or capture, so datasets and sequences
pickle into DataLoader workers.
"""

import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uavfuse.data.attributes import AttributeSource
from uavfuse.data.labels import read_labels
from uavfuse.data.layout import label_path
from uavfuse.data.video import StreamInfo, iter_frames, probe_stream
from uavfuse.errors import DatasetError
from uavfuse.names import MODALITIES, SPLITS

PAIR_MISMATCH_WARN_FRACTION = 0.05


class PairingWarning(UserWarning):
    """The two modalities of a sequence differ in frame count by more than 5 % of the longer one."""


def check_modality(modality: str) -> str:
    """``modality`` if it is one of ``MODALITIES``, else ``DatasetError``."""
    if modality not in MODALITIES:
        raise DatasetError(f"unknown modality {modality!r}; expected one of {', '.join(MODALITIES)}")
    return modality


@dataclass(frozen=True, eq=False)
class Track:
    """Labels of one modality of one sequence, validated against its stream's header.

    ``exist``: bool[T]; ``boxes``: float64[T, 4] ``[x, y, w, h]`` in this modality's pixels, NaN where
    absent; ``T == stream.num_frames``.
    """

    modality: str
    exist: np.ndarray
    boxes: np.ndarray
    stream: StreamInfo
    label_path: Path

    @property
    def num_frames(self) -> int:
        return self.stream.num_frames

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(W, H)`` in pixels."""
        return self.stream.frame_size


def read_track(sequence_dir: Path, modality: str) -> Track:
    """Read and validate ``<sequence_dir>/<modality>.json`` against the modality's stream header."""
    label = label_path(sequence_dir, check_modality(modality))
    exist, boxes = read_labels(label)
    stream = probe_stream(sequence_dir, modality)
    if exist.size != stream.num_frames:
        raise DatasetError(
            f"{label}: {exist.size} labelled frames, but {stream.path} has {stream.num_frames} frames; "
            "they must match exactly"
        )
    exist.setflags(write=False)
    boxes.setflags(write=False)
    return Track(modality, exist, boxes, stream, label)


class Sequence:
    """One sequence folder: per-modality tracks (cached), lazy frames, attributes, paired length."""

    def __init__(self, path: Path, split: str, attribute_source: AttributeSource):
        self.path = Path(path)
        self.name = self.path.name
        self.split = split
        self._attribute_source = attribute_source
        self._tracks: dict[str, Track] = {}
        self._num_frames: int | None = None
        self._attributes: dict | None = None
        self._attributes_read = False

    def __repr__(self) -> str:
        return f"Sequence({self.split}/{self.name})"

    def track(self, modality: str) -> Track:
        """The validated labels of ``modality`` ("infrared" or "visible"); read once, then cached."""
        track = self._tracks.get(modality)
        if track is None:
            track = self._tracks[modality] = read_track(self.path, modality)
        return track

    def frames(
        self, modality: str, start: int = 0, stop: int | None = None, step: int = 1
    ) -> Iterator[np.ndarray]:
        """Lazy iterator of ``modality``'s frames ``start, start + step, ... < stop`` as H x W x 3 uint8 RGB.

        ``stop=None`` means the end of that modality's own stream; pass ``stop=seq.num_frames`` to stay
        within the paired range. Labels are validated first (``track``).
        """
        return iter_frames(self.track(modality).stream, start, stop, step)

    @property
    def num_frames(self) -> int:
        """Paired length: the shorter of the two modalities' frame counts (warns above 5 % apart)."""
        if self._num_frames is None:
            tracks = [self.track(modality) for modality in MODALITIES]
            counts = [track.num_frames for track in tracks]
            shortest, longest = min(counts), max(counts)
            if longest - shortest > PAIR_MISMATCH_WARN_FRACTION * longest:
                listing = ", ".join(f"{t.stream.path} has {t.num_frames}" for t in tracks)
                warnings.warn(
                    f"{self.path}: frame counts differ by {longest - shortest} "
                    f"({100 * (longest - shortest) / longest:.1f} % of {longest}): {listing}; "
                    f"paired length is {shortest}",
                    PairingWarning,
                    stacklevel=2,
                )
            self._num_frames = shortest
        return self._num_frames

    @property
    def attributes(self) -> dict | None:
        """``{"TC": bool | None, ..., "OC": bool | None, "TC_tier": str | None}`` or None if unlisted."""
        if not self._attributes_read:
            self._attributes = self._attribute_source.lookup(self.name)
            self._attributes_read = True
        return None if self._attributes is None else dict(self._attributes)


class AntiUAVDataset:
    """The sequences of one split of an Anti-UAV RGB-T layout root, sorted by name.

    ``len(ds)``, iteration, ``ds[i]`` and ``ds["name"]`` give ``Sequence`` objects.
    """

    def __init__(self, root: str | os.PathLike, split: str):
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: dataset root does not exist or is not a folder")
        if split not in SPLITS:
            raise DatasetError(f"{self.root}: unknown split {split!r}; expected one of {', '.join(SPLITS)}")
        self.split = split
        split_dir = self.root / split
        if not split_dir.is_dir():
            raise DatasetError(f"{split_dir}: split folder does not exist")
        folders = sorted(
            Path(entry.path)
            for entry in os.scandir(split_dir)
            if entry.is_dir() and not entry.name.startswith(".")
        )
        if not folders:
            raise DatasetError(f"{split_dir}: split has no sequence folders")
        for folder in folders:
            if not any(label_path(folder, modality).is_file() for modality in MODALITIES):
                names = " nor ".join(label_path(folder, m).name for m in MODALITIES)
                raise DatasetError(f"{folder}: not a sequence folder: it has neither {names}")
        source = AttributeSource(self.root)
        self.sequences = tuple(Sequence(folder, split, source) for folder in folders)
        self._index = {seq.name: i for i, seq in enumerate(self.sequences)}

    def __repr__(self) -> str:
        return f"AntiUAVDataset({str(self.root)!r}, {self.split!r}): {len(self)} sequences"

    def __len__(self) -> int:
        return len(self.sequences)

    def __iter__(self) -> Iterator[Sequence]:
        return iter(self.sequences)

    def __getitem__(self, key: int | str) -> Sequence:
        if isinstance(key, str):
            if key not in self._index:
                raise KeyError(f"no sequence {key!r} in {self.root / self.split}")
            return self.sequences[self._index[key]]
        return self.sequences[key]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(seq.name for seq in self.sequences)

    def validate(self) -> None:
        """Read every sequence's labels, stream headers and attributes; raise on the first problem.

        Decodes no frame (a frames folder's first JPEG header is parsed, not decoded).
        """
        for seq in self.sequences:
            for modality in MODALITIES:
                seq.track(modality)
            _ = seq.num_frames, seq.attributes  # pairing check; sidecar / att validation
