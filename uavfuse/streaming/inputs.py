"""What ``uavfuse detect`` reads: a video per modality (or an Anti-UAV sequence folder), frame-paired.

A :class:`PairedInput` holds each stream's header facts (:func:`uavfuse.data.video.probe_stream` /
``probe_mp4``: an ``.mp4`` or an extracted-frames folder) and, for a sequence folder with labels, its
labels (``uavfuse.data.dataset.read_track``: each modality's own pixels, checked against its video's
frame count). Paired frame ``t`` is frame ``t`` of every stream, as in the dataset reader; streams of
different lengths are paired over the shorter one, with a :class:`~uavfuse.data.dataset.PairingWarning`
naming both files. Nothing is decoded here.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uavfuse.data.dataset import PairingWarning, check_modality, read_track
from uavfuse.data.layout import frames_dir, label_path, video_path
from uavfuse.data.video import StreamInfo, probe_mp4, probe_stream
from uavfuse.errors import ConfigError, DatasetError
from uavfuse.names import MODALITIES


@dataclass(frozen=True)
class StreamInput:
    """One modality's stream: its header facts and, when labelled, ``exist`` bool[T] and ``boxes``
    float64[T, 4] ``[x, y, w, h]`` in its own pixels (NaN where absent), T = its frame count."""

    modality: str
    info: StreamInfo
    exist: np.ndarray | None = None
    boxes: np.ndarray | None = None


@dataclass(frozen=True)
class PairedInput:
    """The streams of one recording, keyed by modality; ``num_frames`` is the paired length."""

    name: str
    streams: Mapping[str, StreamInput]
    num_frames: int

    @property
    def labelled(self) -> bool:
        """Whether every stream carries labels (then the command scores Acc)."""
        return all(s.exist is not None for s in self.streams.values())

    @property
    def fps(self) -> float | None:
        """The first stream's frame rate from its video header (None for a frames folder)."""
        return next((s.info.fps for s in self.streams.values() if s.info.fps), None)


def paired_length(streams: Mapping[str, StreamInput]) -> int:
    """The shorter stream's frame count; a PairingWarning names both streams when they differ."""
    counts = {m: s.info.num_frames for m, s in streams.items()}
    shortest = min(counts.values())
    if len(set(counts.values())) > 1:
        listing = ", ".join(f"{streams[m].info.path} has {n}" for m, n in counts.items())
        warnings.warn(
            f"the streams differ in length ({listing} frames): pairing the first {shortest} frames",
            PairingWarning,
            stacklevel=2,
        )
    return shortest


def open_videos(paths: Mapping[str, str | Path | None]) -> PairedInput:
    """The given videos (``{modality: path or None}``; at least one) as an unlabelled paired input; a
    missing or unreadable file is a DatasetError naming it."""
    given = {check_modality(m): Path(p).expanduser() for m, p in paths.items() if p is not None}
    if not given:
        raise ConfigError(
            "detect needs a video: pass visible=<rgb.mp4> and/or infrared=<ir.mp4>, or sequence="
        )
    streams = {m: StreamInput(m, probe_mp4(path)) for m, path in given.items()}
    name = "+".join(path.stem for path in given.values())
    return PairedInput(name, streams, paired_length(streams))


def open_sequence(folder: str | Path) -> PairedInput:
    """An Anti-UAV sequence folder (``<modality>.mp4`` or ``<modality>/000001.jpg …``, and
    ``<modality>.json`` labels where present; see ``uavfuse.data.layout``): every modality that has a
    stream, labelled where its labels file exists."""
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise DatasetError(f"{folder}: sequence folder does not exist")
    streams = {}
    for modality in MODALITIES:
        if not (video_path(folder, modality).exists() or frames_dir(folder, modality).is_dir()):
            continue
        if label_path(folder, modality).is_file():
            track = read_track(folder, modality)
            streams[modality] = StreamInput(modality, track.stream, track.exist, track.boxes)
        else:
            streams[modality] = StreamInput(modality, probe_stream(folder, modality))
    if not streams:
        names = ", ".join(f"{m}.mp4 or {m}/" for m in MODALITIES)
        raise DatasetError(f"{folder}: not an Anti-UAV sequence folder: it has none of {names}")
    return PairedInput(folder.name, streams, paired_length(streams))
