"""The version of the code that computes an evaluation's numbers, for the evaluation's identity.

A hash of the sources of the modules an evaluation runs: the evidential maths, the metrics, the
evaluation itself, the fusion method table and the records modules it reads (:data:`SOURCES`, relative to the
package). Editing any of them gives a new version, so a rerun evaluates anew instead of reusing a
result the new code would not produce; editing anything else (training, reports) does not.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
SOURCES = (
    "evidential",
    "metrics",
    "evaluation",
    "fusion",
    "records/paired.py",
    "records/schema.py",
)


def source_files() -> list[Path]:
    """The ``.py`` files of :data:`SOURCES`, sorted by their path relative to the package."""
    files: list[Path] = []
    for entry in SOURCES:
        path = PACKAGE / entry
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path]
    return sorted(files, key=lambda p: p.relative_to(PACKAGE).as_posix())


@functools.cache
def code_version() -> str:
    """16 hex characters of sha256 over each source's relative path and bytes."""
    digest = hashlib.sha256()
    for path in source_files():
        digest.update(path.relative_to(PACKAGE).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:16]
