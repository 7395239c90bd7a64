"""Content-addressed artifacts: every stage output lives under a key derived from what produced it.

Contract (DESIGN.md §1): ``key = sha256(stage name, the stage's resolved config, upstream keys, package
version)``; an artifact is a folder ``<root>/<stage>/<key>/`` holding ``meta.json`` plus payload files.
It is produced in a working folder ``<root>/<stage>/<key>.partial/`` and renamed into place only once
complete, so a crash never leaves something that looks finished; the working folder survives a crash
and is handed to the next attempt, which lets a killed training stage resume from its last checkpoint
there. An exclusive ``fcntl`` lock per key makes parallel jobs that need the same artifact build it once:
the others wait and then reuse it.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import json
import math
import os
import shutil
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavfuse import __version__
from uavfuse.errors import ConfigError

META_FILE = "meta.json"


def _canonical(value: Any) -> Any:
    """JSON-ready form with sorted keys; floats keep full precision; paths become strings."""
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"artifact config values must be JSON-like, got {type(value).__name__}: {value!r}")


def artifact_key(stage: str, config: Mapping[str, Any], upstream: Mapping[str, str] | None = None) -> str:
    """Hex key (16 chars of sha256) of a stage's config, its upstream keys and the package version."""
    payload = {
        "stage": stage,
        "config": _canonical(config),
        "upstream": _canonical(upstream or {}),
        "version": __version__,
    }
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


class MissingArtifactError(ConfigError):
    """A read-only store was asked for an artifact that has not been built."""


@dataclass(frozen=True)
class Artifact:
    """A finished artifact folder and its metadata."""

    stage: str
    key: str
    path: Path

    @functools.cached_property
    def meta(self) -> dict[str, Any]:
        """``meta.json``, read once (a finished artifact never changes)."""
        return json.loads((self.path / META_FILE).read_text())


class ArtifactStore:
    """Artifacts under one root folder; ``get_or_build`` is the only way a stage output comes to exist.
    A ``read_only`` store (the evaluation phase of a sweep) never builds: a missing artifact is an error."""

    def __init__(self, root: str | Path, *, read_only: bool = False):
        self.root = Path(root)
        self.read_only = read_only

    def path(self, stage: str, key: str) -> Path:
        return self.root / stage / key

    def find(self, stage: str, key: str) -> Artifact | None:
        """The finished artifact, or None if it has not been built (partial work does not count)."""
        path = self.path(stage, key)
        return Artifact(stage, key, path) if (path / META_FILE).is_file() else None

    @contextlib.contextmanager
    def _lock(self, stage: str, key: str) -> Iterator[None]:
        lock_dir = self.root / stage
        lock_dir.mkdir(parents=True, exist_ok=True)
        with open(lock_dir / f"{key}.lock", "w") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def get_or_build(
        self,
        stage: str,
        config: Mapping[str, Any],
        build: Callable[[Path], Mapping[str, Any] | None],
        *,
        upstream: Mapping[str, str] | None = None,
    ) -> tuple[Artifact, bool]:
        """Return ``(artifact, built)``; ``build(workdir)`` writes the payload into ``workdir`` only when
        the artifact is missing. ``workdir`` may hold a previous, interrupted attempt's files (resume).
        The returned mapping from ``build`` is stored in ``meta.json`` next to config and upstream keys.
        """
        key = artifact_key(stage, config, upstream)
        if self.read_only:
            found = self.find(stage, key)
            if found is None:
                raise MissingArtifactError(
                    f"artifact {stage}/{key} is not in {self.root} and this store is read-only "
                    "(an evaluation job never trains): run the train phase first (make sweep does)"
                )
            return found, False
        with self._lock(stage, key):
            found = self.find(stage, key)
            if found is not None:
                return found, False
            final = self.path(stage, key)
            work = final.with_name(f"{key}.partial")
            work.mkdir(parents=True, exist_ok=True)
            extra = build(work) or {}
            meta = {
                "stage": stage,
                "key": key,
                "version": __version__,
                "config": _canonical(config),
                "upstream": _canonical(upstream or {}),
                "result": _canonical(dict(extra)),
            }
            tmp_meta = work / f"{META_FILE}.tmp"
            tmp_meta.write_text(json.dumps(meta, indent=2, sort_keys=True))
            os.replace(tmp_meta, work / META_FILE)
            if final.exists():  # a stale folder without meta.json: never complete, safe to drop
                shutil.rmtree(final)
            os.replace(work, final)
            return Artifact(stage, key, final), True
