"""Video streams of one modality: an ``.mp4`` file or an extracted-frames folder (``000001.jpg`` ...).

``probe_stream`` reads headers only: for an mp4, OpenCV's ``CAP_PROP_FRAME_COUNT`` /
``CAP_PROP_FRAME_WIDTH`` / ``CAP_PROP_FRAME_HEIGHT`` / ``CAP_PROP_FPS`` (the header's frame count is
authoritative: decoding that ends before it is an error); for a frames folder, the file listing (numbers
must run 1..N without gaps) and the first JPEG's header. OpenCV cannot read a JPEG's size without
decoding it, and Pillow is not one of our dependencies, so ``jpeg_size`` parses the SOF segment itself
(a few lines of the JPEG standard, ITU T.81 B.2).

``iter_frames`` decodes lazily, one frame in memory at a time, as ``H x W x 3`` uint8, RGB by default.
For an mp4 it wraps ``cv2.VideoCapture`` (released in ``finally``, so also when the consumer stops
early); frames skipped by ``start``/``step`` are passed with ``grab()`` (no colour conversion or copy),
and a gap of at least ``SEEK_MIN_GAP`` frames is crossed with ``CAP_PROP_POS_FRAMES`` instead, which
OpenCV's FFmpeg backend implements as a key-frame seek plus decoding forward to the exact frame (exact
for constant-frame-rate files such as the release's). The reported position is checked after each
seek; if it disagrees, the stream is reopened and only grabbed forward from then on. Every decoded
frame must have the probed size.
"""

import os
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from uavfuse.data.layout import FRAME_DIGITS, FRAME_EXT, frame_filename, frames_dir, video_path
from uavfuse.errors import DatasetError

SEEK_MIN_GAP = 300
"""Skips of at least this many frames seek instead of ``grab()``-ing. A seek decodes forward from the
previous key frame, at most one key-frame interval (x264's default maximum is 250 frames), so beyond
that it never decodes more than grabbing would."""

_FRAME_NAME = re.compile(rf"^(\d{{{FRAME_DIGITS}}}){re.escape(FRAME_EXT)}$")
# SOF0..SOF15 carry the frame size; C4 (DHT), C8 (JPG extension) and CC (DAC) share the range but do not.
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


@dataclass(frozen=True)
class StreamInfo:
    """Header facts of one modality's stream. ``frame_size`` is ``(W, H)`` in pixels."""

    path: Path
    kind: str  # "mp4" (path is the file) or "frames" (path is the folder)
    num_frames: int
    frame_size: tuple[int, int]
    fps: float | None  # from the mp4 header; None for a frames folder


def jpeg_size(path: Path) -> tuple[int, int]:
    """``(W, H)`` of a baseline or progressive JPEG from its SOF segment, without decoding pixels."""
    with open(path, "rb") as handle:
        if handle.read(2) != b"\xff\xd8":
            raise DatasetError(f"{path}: not a JPEG file (no SOI marker)")
        while True:
            byte = handle.read(1)
            if byte != b"\xff":
                raise DatasetError(f"{path}: corrupt or truncated JPEG, no frame header found")
            while byte == b"\xff":  # fill bytes before a marker code
                byte = handle.read(1)
            if not byte:
                raise DatasetError(f"{path}: truncated JPEG, no frame header found")
            marker = byte[0]
            if 0xD0 <= marker <= 0xD7 or marker == 0x01:  # stand-alone markers
                continue
            if marker in (0xD9, 0xDA):
                raise DatasetError(f"{path}: JPEG has no frame header before its scan data")
            head = handle.read(2)
            if len(head) < 2:
                raise DatasetError(f"{path}: truncated JPEG segment")
            (length,) = struct.unpack(">H", head)
            if marker in _SOF_MARKERS:
                body = handle.read(5)
                if len(body) < 5:
                    raise DatasetError(f"{path}: truncated JPEG frame header")
                height, width = struct.unpack(">HH", body[1:5])
                if width == 0 or height == 0:
                    raise DatasetError(f"{path}: JPEG frame header gives size {width}x{height}")
                return width, height
            handle.seek(length - 2, os.SEEK_CUR)


def probe_mp4(path: Path) -> StreamInfo:
    """Header facts of an mp4 (or any file OpenCV's FFmpeg backend opens); no frame is decoded."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: video file does not exist")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise DatasetError(f"{path}: video cannot be opened by OpenCV (unreadable or unsupported)")
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    if count <= 0:
        raise DatasetError(f"{path}: video header reports {count} frames")
    if width <= 0 or height <= 0:
        raise DatasetError(f"{path}: video header reports frame size {width}x{height}")
    return StreamInfo(path, "mp4", count, (width, height), fps if fps > 0 else None)


def probe_frames_dir(path: Path) -> StreamInfo:
    """Header facts of an extracted-frames folder: files ``000001.jpg`` .. ``N.jpg`` without gaps.

    Files not ending in ``.jpg`` (and hidden files) are ignored; a ``.jpg`` not named by six digits is an
    error. The frame size is read from the first JPEG's header.
    """
    path = Path(path)
    try:
        names = [
            e.name for e in os.scandir(path) if e.name.endswith(FRAME_EXT) and not e.name.startswith(".")
        ]
    except OSError as exc:
        raise DatasetError(f"{path}: frames folder cannot be listed ({exc})") from exc
    if not names:
        raise DatasetError(f"{path}: frames folder has no {FRAME_EXT} frames")
    bad = [name for name in names if not _FRAME_NAME.match(name)]
    if bad:
        raise DatasetError(
            f"{path}: frame file {sorted(bad)[0]!r} is not named by {FRAME_DIGITS} digits (000001{FRAME_EXT})"
        )
    numbers = np.sort(np.array([int(name[:FRAME_DIGITS]) for name in names]))
    expected = np.arange(1, numbers.size + 1)
    gaps = np.flatnonzero(numbers != expected)
    if gaps.size:
        missing = frame_filename(int(expected[gaps[0]]) - 1)
        raise DatasetError(
            f"{path}: frame numbering has a gap: {missing} is missing ({numbers.size} frames, last "
            f"{frame_filename(int(numbers[-1]) - 1)}); frames must run from {frame_filename(0)} without gaps"
        )
    first = path / frame_filename(0)
    return StreamInfo(path, "frames", int(numbers.size), jpeg_size(first), None)


def probe_stream(sequence_dir: Path, modality: str) -> StreamInfo:
    """The stream of ``modality`` in ``sequence_dir``: ``<modality>.mp4`` if present, else ``<modality>/``."""
    mp4 = video_path(sequence_dir, modality)
    if mp4.exists():
        return probe_mp4(mp4)
    folder = frames_dir(sequence_dir, modality)
    if folder.is_dir():
        return probe_frames_dir(folder)
    raise DatasetError(f"{mp4}: video missing (and no extracted-frames folder {folder}/)")


def _check_shape(frame: np.ndarray, info: StreamInfo, index: int) -> None:
    width, height = info.frame_size
    if frame.shape != (height, width, 3):
        raise DatasetError(
            f"{info.path}: frame {index} decodes to {frame.shape[1]}x{frame.shape[0]}, "
            f"the stream's size is {width}x{height}"
        )


def _open(info: StreamInfo) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(str(info.path))
    if not cap.isOpened():
        cap.release()
        raise DatasetError(f"{info.path}: video cannot be opened by OpenCV (unreadable or unsupported)")
    return cap


def _ended_early(info: StreamInfo, index: int) -> DatasetError:
    return DatasetError(
        f"{info.path}: decoding stopped at frame {index}; the header reports {info.num_frames} frames"
    )


def _grab_forward(cap: cv2.VideoCapture, info: StreamInfo, position: int, target: int) -> None:
    for index in range(position, target):
        if not cap.grab():
            raise _ended_early(info, index)


def _iter_mp4(info: StreamInfo, indices: range) -> Iterator[np.ndarray]:
    cap = _open(info)
    try:
        position = 0  # index of the frame the next read() returns
        can_seek = True
        for index in indices:
            if can_seek and index - position >= SEEK_MIN_GAP:
                cap.set(cv2.CAP_PROP_POS_FRAMES, index)
                if int(cap.get(cv2.CAP_PROP_POS_FRAMES)) != index:  # inexact: grab from here on
                    can_seek = False
                    cap.release()
                    cap = _open(info)
                    _grab_forward(cap, info, 0, index)
            else:
                _grab_forward(cap, info, position, index)
            ok, frame = cap.read()
            if not ok:
                raise _ended_early(info, index)
            position = index + 1
            _check_shape(frame, info, index)
            yield frame
    finally:
        cap.release()


def _iter_jpegs(info: StreamInfo, indices: range) -> Iterator[np.ndarray]:
    for index in indices:
        file = info.path / frame_filename(index)
        frame = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if frame is None:
            raise DatasetError(f"{file}: frame {index} cannot be read as an image")
        _check_shape(frame, info, index)
        yield frame


def iter_frames(
    info: StreamInfo, start: int = 0, stop: int | None = None, step: int = 1, rgb: bool = True
) -> Iterator[np.ndarray]:
    """Frames ``start, start + step, ...`` below ``stop`` (clipped to the stream), one at a time.

    Each is an ``H x W x 3`` uint8 array, RGB (``rgb=True``) or OpenCV's BGR. Arguments are checked
    now; nothing is opened until the first frame is requested.
    """
    for name, value in (("start", start), ("step", step)):
        if not isinstance(value, int | np.integer) or isinstance(value, bool):
            raise TypeError(f"{name} must be an int, got {value!r}")
    if stop is not None and (not isinstance(stop, int | np.integer) or isinstance(stop, bool)):
        raise TypeError(f"stop must be an int or None, got {stop!r}")
    if start < 0 or step < 1 or (stop is not None and stop < 0):
        raise ValueError(f"need start >= 0, stop >= 0 or None, step >= 1; got {start}, {stop}, {step}")
    end = info.num_frames if stop is None else min(int(stop), info.num_frames)
    indices = range(int(start), end, int(step))
    frames = _iter_mp4(info, indices) if info.kind == "mp4" else _iter_jpegs(info, indices)
    return _to_rgb(frames) if rgb else frames


def _to_rgb(frames: Iterator[np.ndarray]) -> Iterator[np.ndarray]:
    try:
        for frame in frames:
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    finally:
        frames.close()  # release the capture now, also when the consumer stops early
