"""A dataset's content fingerprint: what an artifact key says about its data, whatever its path.

Two copies of the same data — another clone that generated the same synthetic set, the benchmark
mounted elsewhere on a cluster node — give the same fingerprint; no path, mtime or inode enters it.

- Synthetic (``<root>/synth.json`` present): the generator's ``config_hash`` (its config and generator
  version fix every byte the generator writes).
- Real: SHA-256 over every label file's bytes, every video's size and first :data:`VIDEO_HEADER_BYTES`
  bytes (its container header: codec, frame count and size), every extracted frame's size, and the
  attribute sidecars (``attributes.csv``, ``att/*.txt``), each keyed by its path relative to the root.

Cached per resolved root for the life of the process (a study reads the same data throughout).
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

from uavfuse.data.layout import LABEL_EXT, VIDEO_EXT
from uavfuse.data.synth.writer import MANIFEST
from uavfuse.errors import DatasetError

VIDEO_HEADER_BYTES = 1 << 16
FRAME_SUFFIXES = (".jpg", ".jpeg", ".png")
SIDECARS = ("attributes.csv", "att")


def dataset_fingerprint(root: str | Path) -> str:
    """The fingerprint of the dataset at ``root`` (module docs): ``synth:<hash>`` or ``files:<hash>``."""
    return _fingerprint(str(Path(root).expanduser().resolve()))


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (e.g. initial weights: the key names them by content, not by path)."""
    file = Path(path).expanduser()
    if not file.is_file():
        raise DatasetError(f"{file}: file not found")
    return hashlib.sha256(file.read_bytes()).hexdigest()


@functools.cache
def _fingerprint(root: str) -> str:
    path = Path(root)
    if not path.is_dir():
        raise DatasetError(f"{path}: dataset root not found")
    manifest = path / MANIFEST
    if manifest.is_file():
        try:
            return "synth:" + str(json.loads(manifest.read_text(encoding="utf-8"))["config_hash"])
        except (ValueError, KeyError, TypeError) as err:
            raise DatasetError(f"{manifest}: not a synthetic dataset manifest ({err})") from err
    digest = hashlib.sha256()
    for file in sorted(p for p in path.rglob("*") if p.is_file()):
        rel = file.relative_to(path).as_posix()
        if file.suffix == LABEL_EXT or rel.split("/", 1)[0] in SIDECARS:
            content = file.read_bytes()
        elif file.suffix == VIDEO_EXT:
            with file.open("rb") as handle:
                content = str(file.stat().st_size).encode() + b"\0" + handle.read(VIDEO_HEADER_BYTES)
        elif file.suffix.lower() in FRAME_SUFFIXES:
            content = str(file.stat().st_size).encode()
        else:
            continue
        digest.update(rel.encode() + b"\0" + hashlib.sha256(content).digest())
    return "files:" + digest.hexdigest()[:32]
