"""A new sqlite tracking database, created in milliseconds instead of seconds.

MLflow creates a sqlite database by running its whole chain of schema migrations (about 5 s on a
2-core CPU), and every new study, test folder and copied study pays it. :func:`prepare_database`
instead copies an empty database that this MLflow version already migrated, kept once per version
in the user's cache (``$XDG_CACHE_HOME/uavfuse``, default ``~/.cache/uavfuse``), and points the copy's
``Default`` experiment where MLflow would have (``<cwd>/mlruns/0``). Any other URI, an existing file,
or a cache that cannot be written leaves the creation to MLflow. Copies appear atomically: a
concurrent job sees no database or a whole one.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import tempfile
import uuid
from pathlib import Path

import mlflow
from mlflow.tracking import MlflowClient

SQLITE = "sqlite:///"


def cache_dir() -> Path:
    """The user's cache folder of this package."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "uavfuse"


def prepare_database(tracking_uri: str) -> None:
    """Create the sqlite database of ``tracking_uri`` from the migrated template if it does not exist."""
    if not tracking_uri.startswith(SQLITE):
        return
    path = Path(tracking_uri.removeprefix(SQLITE))
    if path.exists():
        return
    try:
        template = _template()
        path.parent.mkdir(parents=True, exist_ok=True)
        _copy_new(template, path)
    except OSError:  # an unwritable cache or folder: MLflow creates the database itself
        return


def _template() -> Path:
    """The migrated empty database of this MLflow version (built on first use)."""
    template = cache_dir() / f"mlflow-{mlflow.__version__}-empty.db"
    if not template.exists():
        template.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=template.parent) as tmp:
            built = Path(tmp) / template.name
            MlflowClient(f"{SQLITE}{built}").search_experiments()  # runs the migrations
            os.replace(built, template)
    return template


def _copy_new(template: Path, path: Path) -> None:
    """Copy ``template`` to ``path`` unless ``path`` appears meanwhile (then keep that one)."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}")  # created with the umask's permissions
    try:
        shutil.copyfile(template, tmp)
        with sqlite3.connect(tmp) as db:
            location = (Path.cwd() / "mlruns" / "0").as_posix()
            db.execute("UPDATE experiments SET artifact_location = ? WHERE experiment_id = 0", (location,))
        db.close()
        try:
            os.link(tmp, path)  # fails if a concurrent job created the database first
        except FileExistsError:
            pass
    finally:
        tmp.unlink(missing_ok=True)
