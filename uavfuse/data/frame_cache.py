"""Decoded-frame cache: a sequence's video stored once as JPEGs at network resolution, for random access.

Decoding an mp4 gives frames in order only; training samples frames at random. ``FrameCache`` writes a
modality's frames once as ``<cache_dir>/<resolution>/<split>/<sequence>/<modality>/000001.jpg ...`` (the
extracted-frames layout) with a ``.source.json`` manifest (source path, byte size, modification time,
frame count and size, JPEG quality, network input and stored frame size), and ``read`` returns one frame
as h x w x 3 uint8 RGB.

- Resolution: with ``img_size`` = (H', W') (the network input) each frame is stored resized to the size
  :func:`~uavfuse.data.letterbox.letterbox` gives it inside that input, before padding (the resize
  step, :func:`~uavfuse.data.letterbox.resize_to_fit`), under ``<resolution>`` = ``<H'>x<W'>``; so a
  loader decodes a 640×360 JPEG instead of a 1920×1080 one (7× fewer bytes), and another ``img_size``
  gets its own folder. A frame the letterbox would enlarge is stored at its own size (enlarging adds
  bytes, not information). ``img_size=None`` stores native frames under ``native``.
- JPEG is lossy: at the default quality 95 a cached frame differs from the decoded (and resized) video
  by a few grey levels.

- Atomic: frames are written into a temporary sibling folder ``.<modality>.tmp-*`` that is renamed to
  ``<modality>`` only after the last frame and the manifest are on disk, so an interrupted extraction
  never looks complete. On an exception the temporary folder is removed; one left by a killed process
  is never read and may be deleted.
- Stale entries (the source video changed, or another quality was asked for) are re-extracted.
- A stream that already is a frames folder at the stored size is read in place, never copied (no second
  lossy encoding); one that needs resizing is cached like a video.
- Workers: a ``FrameCache`` holds the cache folder, the quality and a set of entries already checked in
  this process; no file handle, so it pickles into DataLoader workers. ``read`` extracts on first use,
  from any process; concurrent extractions of one stream are safe (the first rename wins, the others
  discard their copy) but wasteful, so call ``materialise`` for the training sequences in the main
  process first. Use one cache folder per dataset root: entries are keyed by split and sequence name.
"""

import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path

import cv2
import numpy as np

from uavfuse.data.dataset import Sequence
from uavfuse.data.layout import frame_filename
from uavfuse.data.letterbox import letterbox_geometry, resize_to_fit
from uavfuse.data.video import StreamInfo, iter_frames
from uavfuse.errors import DatasetError

MANIFEST = ".source.json"


def _write_jpeg(path: Path, bgr: np.ndarray, quality: int) -> None:
    if not cv2.imwrite(str(path), bgr, [cv2.IMWRITE_JPEG_QUALITY, quality]):
        raise DatasetError(f"{path}: cannot write JPEG")


def _read_manifest(folder: Path) -> dict | None:
    try:
        return json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


class FrameCache:
    """JPEG cache of decoded streams under ``cache_dir`` at network input ``img_size`` (H, W; None =
    native frames); ``quality`` is OpenCV's JPEG quality (0-100)."""

    def __init__(
        self, cache_dir: str | os.PathLike, quality: int = 95, img_size: tuple[int, int] | None = None
    ):
        if isinstance(quality, bool) or not isinstance(quality, int) or not 0 <= quality <= 100:
            raise ValueError(f"JPEG quality must be an int in [0, 100], got {quality!r}")
        self.cache_dir = Path(cache_dir)
        self.quality = quality
        self.img_size = None if img_size is None else (int(img_size[0]), int(img_size[1]))
        self._checked: set[str] = set()

    @property
    def resolution(self) -> str:
        """The sub-folder of this resolution: ``<H>x<W>`` of the network input, or ``native``."""
        return "native" if self.img_size is None else "{}x{}".format(*self.img_size)

    def stored_size(self, frame_size: tuple[int, int]) -> tuple[int, int]:
        """(w, h) of the cached frames of a stream whose frames are ``frame_size`` = (W, H): the
        letterboxed size when it is smaller, else (native, or a frame the letterbox enlarges) W, H."""
        native = (int(frame_size[0]), int(frame_size[1]))
        if self.img_size is None:
            return native
        size = letterbox_geometry(native, self.img_size).size
        return size if size[0] * size[1] < native[0] * native[1] else native

    def stream_dir(self, seq: Sequence, modality: str) -> Path:
        """Where ``modality`` of ``seq`` is (or would be) cached."""
        return self.cache_dir / self.resolution / seq.split / seq.name / modality

    def _in_place(self, stream: StreamInfo) -> bool:
        """A frames folder already at the stored size is read where it is."""
        return stream.kind == "frames" and self.stored_size(stream.frame_size) == tuple(stream.frame_size)

    def _manifest(self, stream: StreamInfo) -> dict:
        stat = stream.path.stat()
        return {
            "source": str(stream.path.resolve()),
            "bytes": stat.st_size,
            "mtime_ns": stat.st_mtime_ns,
            "num_frames": stream.num_frames,
            "frame_size": list(stream.frame_size),
            "quality": self.quality,
            "img_size": None if self.img_size is None else list(self.img_size),
            "stored_size": list(self.stored_size(stream.frame_size)),
        }

    def is_complete(self, seq: Sequence, modality: str) -> bool:
        """True if the cached copy exists and matches the current source (or the source is a folder)."""
        stream = seq.track(modality).stream
        if self._in_place(stream):
            return True
        return _read_manifest(self.stream_dir(seq, modality)) == self._manifest(stream)

    def materialise(self, seq: Sequence, modality: str) -> Path:
        """Extract ``modality`` of ``seq`` unless an up-to-date copy exists; return its frames folder."""
        stream = seq.track(modality).stream
        if self._in_place(stream):
            return stream.path
        final = self.stream_dir(seq, modality)
        key = str(final)
        if key in self._checked:
            return final
        manifest = self._manifest(stream)
        if _read_manifest(final) != manifest:
            self._extract(stream, final, manifest)
        self._checked.add(key)
        return final

    def _extract(self, stream: StreamInfo, final: Path, manifest: dict) -> None:
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent))
        try:
            resize = self.stored_size(stream.frame_size) != tuple(stream.frame_size)
            # iter_frames yields exactly stream.num_frames frames or raises DatasetError
            for index, frame in enumerate(iter_frames(stream, rgb=False)):
                if resize:
                    frame = resize_to_fit(frame, self.img_size)
                _write_jpeg(tmp / frame_filename(index), frame, self.quality)
            (tmp / MANIFEST).write_text(json.dumps(manifest), encoding="utf-8")
            if final.exists():  # stale copy: move it aside atomically, then delete it
                stale = final.parent / f".{final.name}.stale-{uuid.uuid4().hex}"
                os.rename(final, stale)
                shutil.rmtree(stale, ignore_errors=True)
            try:
                os.rename(tmp, final)
            except OSError:
                if _read_manifest(final) != manifest:  # not a concurrent twin that won the race
                    raise
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def read(self, seq: Sequence, modality: str, index: int) -> np.ndarray:
        """Frame ``index`` (0-based) of ``modality`` of ``seq`` at the stored size (h x w x 3 uint8 RGB,
        :meth:`stored_size`); extracts if needed."""
        num_frames = seq.track(modality).num_frames
        if not 0 <= index < num_frames:
            raise IndexError(f"frame {index} out of range for {seq!r} {modality} ({num_frames} frames)")
        file = self.materialise(seq, modality) / frame_filename(index)
        bgr = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DatasetError(f"{file}: cached frame cannot be read")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
