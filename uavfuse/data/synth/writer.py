"""Write a synthetic dataset in the Anti-UAV RGB-T layout, atomically and idempotently.

``generate_dataset(cfg, root)`` writes ``<root>/{train,val,test}/<sequence>/{infrared,visible}.{mp4,json}``,
``<root>/attributes.csv`` (``uavfuse.data.attributes.write_attributes_sidecar``) and last the manifest
``<root>/synth.json`` (format tag, generator version, the full config, its ``config_hash``, the summary
and one record per sequence). Videos: OpenCV ``VideoWriter`` with fourcc ``mp4v`` at ``cfg.fps``,
frames handed over as BGR. Labels: ``{"exist": [...], "gt_rect": [...]}`` (``labels.ModalityLabels``).

Atomicity: everything is written into a hidden sibling folder ``.<root name>.tmp-<random>`` that is
renamed to ``root`` only when complete, and removed if anything fails, so no half-written dataset ever
sits at ``root``. Existing ``root``:

- complete dataset with the same ``config_hash`` -> nothing is done (``created=False``);
- a synthetic dataset (has ``synth.json``) with another hash, or incomplete -> ``DatasetError``
  unless ``overwrite=True``, which replaces it (new folder renamed in, old one deleted afterwards);
- an empty folder is used; any other non-empty folder -> ``DatasetError`` even with ``overwrite``
  (we never delete data we did not generate).

Sequences are generated independently (each from its own seed), in ``num_workers`` processes when
more than one (``forkserver`` start method where available, else ``spawn``; one OpenCV thread per
worker); the output does not depend on ``num_workers``.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import time
import uuid
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2

from uavfuse.console import Progress
from uavfuse.data.attributes import ATTRIBUTE_FLAGS, write_attributes_sidecar
from uavfuse.data.layout import ATTRIBUTES_CSV, label_path, video_path
from uavfuse.data.synth.config import (
    GENERATOR_VERSION,
    SynthConfig,
    as_synth_config,
    config_dict,
    config_hash,
    validate_config,
)
from uavfuse.data.synth.render import RENDERERS
from uavfuse.data.synth.sequence import plan_labels, plan_sequence
from uavfuse.data.synth.trajectory import check_nominal_geometry
from uavfuse.errors import DatasetError
from uavfuse.names import MODALITIES, SPLITS

MANIFEST = "synth.json"
FORMAT = "uavfuse-synth"


@dataclass(frozen=True)
class SynthSummary:
    """What ``generate_dataset`` produced (or found already in place when ``created`` is False).

    ``splits``: sequence names per split; ``frames``: frames per split (each modality has as many);
    ``presence``: share of frames with ``exist = 1`` per modality over the dataset;
    ``attribute_counts``: sequences per attribute flag and per ``TC_<tier>``; ``seconds``: wall time.
    """

    root: str
    config_hash: str
    created: bool
    splits: dict[str, list[str]]
    frames: dict[str, int]
    presence: dict[str, float]
    attribute_counts: dict[str, int]
    seconds: float

    def as_dict(self) -> dict:
        return asdict(self)


def _write_video(path: Path, frames, fps: float, size: tuple[int, int]) -> int:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
    if not writer.isOpened():
        raise DatasetError(f"{path}: OpenCV cannot open an mp4v video writer here (FFmpeg backend missing?)")
    count = 0
    try:
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            count += 1
    finally:
        writer.release()
    if not path.is_file() or path.stat().st_size == 0:
        raise DatasetError(f"{path}: video writer produced no file")
    return count


def write_sequence(cfg: SynthConfig, split: str, index: int, out: Path) -> dict:
    """Generate sequence ``index`` of ``split`` into ``out/<split>/<name>/``; return its record."""
    plan = plan_sequence(cfg, split, index)
    labels, attributes = plan_labels(plan)
    seq_dir = Path(out) / split / plan.name
    seq_dir.mkdir(parents=True, exist_ok=False)
    present = {}
    for modality in MODALITIES:
        lab = labels[modality]
        label_path(seq_dir, modality).write_text(json.dumps(lab.to_json()), encoding="utf-8")
        count = _write_video(
            video_path(seq_dir, modality), RENDERERS[modality](plan), cfg.fps, lab.frame_size
        )
        if count != plan.n_frames:
            raise DatasetError(
                f"{video_path(seq_dir, modality)}: wrote {count} frames, expected {plan.n_frames}"
            )
        present[modality] = int(lab.exist.sum())
    return {
        "name": plan.name,
        "split": split,
        "n_frames": plan.n_frames,
        "present": present,
        "attributes": attributes,
        "events": [[e.kind, e.start, e.stop, e.modality] for e in plan.traj.events],
    }


def _job(args: tuple) -> dict:
    return write_sequence(*args)


def _worker_init() -> None:
    cv2.setNumThreads(1)


def _pool_context():
    """``forkserver`` (Linux): workers fork from a clean server that has imported this module but never
    run threaded OpenCV code; forking the caller directly can deadlock once OpenCV's thread pool is
    up. ``spawn`` where there is no forkserver."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([__name__])
        return context
    return multiprocessing.get_context("spawn")


def _summary(root: Path, h: str, records: list[dict], created: bool, seconds: float) -> SynthSummary:
    splits = {split: [r["name"] for r in records if r["split"] == split] for split in SPLITS}
    frames = {split: sum(r["n_frames"] for r in records if r["split"] == split) for split in SPLITS}
    total = sum(frames.values())
    presence = {m: (sum(r["present"][m] for r in records) / total if total else 0.0) for m in MODALITIES}
    counts = {flag: sum(bool(r["attributes"][flag]) for r in records) for flag in ATTRIBUTE_FLAGS}
    for tier in ("easy", "mid", "hard"):
        counts[f"TC_{tier}"] = sum(r["attributes"]["TC_tier"] == tier for r in records)
    return SynthSummary(str(root), h, created, splits, frames, presence, counts, seconds)


def _complete(root: Path, manifest: dict) -> bool:
    if not (root / ATTRIBUTES_CSV).is_file():
        return False
    for record in manifest.get("sequences", []):
        seq_dir = root / record["split"] / record["name"]
        for modality in MODALITIES:
            for path in (video_path(seq_dir, modality), label_path(seq_dir, modality)):
                if not path.is_file() or path.stat().st_size == 0:
                    return False
    return True


def _existing(root: Path, h: str, overwrite: bool) -> dict | None:
    """The manifest of an identical complete dataset at ``root`` (-> no-op), else None if ``root``
    may be (re)written; raises ``DatasetError`` otherwise."""
    if not root.exists():
        return None
    if not root.is_dir():
        raise DatasetError(f"{root}: exists and is not a folder")
    if not any(root.iterdir()):
        return None
    manifest_path = root / MANIFEST
    if not manifest_path.is_file():
        raise DatasetError(
            f"{root}: folder is not empty and holds no {MANIFEST}, so it is not a synthetic dataset; "
            "refusing to write into or delete it (choose another out=)"
        )
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        manifest = {"error": str(exc)}
    old = manifest.get("config_hash") if isinstance(manifest, dict) else None
    if old == h and _complete(root, manifest):
        return manifest
    if overwrite:
        return None
    why = (
        "is incomplete"
        if old == h
        else f"was generated from a different config or generator version (config_hash {str(old)[:12]}, "
        f"this config {h[:12]})"
    )
    raise DatasetError(f"{root}: the synthetic dataset there {why}; pass overwrite=true to replace it")


def generate_dataset(
    cfg: SynthConfig,
    root: str | os.PathLike,
    *,
    overwrite: bool = False,
    num_workers: int = 1,
    progress: bool = True,
) -> SynthSummary:
    """Generate the dataset of ``cfg`` (a ``SynthConfig`` or a matching DictConfig/dict) at ``root``.

    Same config and seed -> byte-identical labels, sidecar and manifest, identical frames. Returns a
    ``SynthSummary``; see the module docstring for what happens when ``root`` exists.
    """
    started = time.perf_counter()
    cfg = as_synth_config(cfg)
    validate_config(cfg)
    check_nominal_geometry(cfg)
    root = Path(root).expanduser().absolute()
    h = config_hash(cfg)
    existing = _existing(root, h, overwrite)
    if existing is not None:
        records = existing["sequences"]
        return _summary(root, h, records, created=False, seconds=time.perf_counter() - started)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = root.parent / f".{root.name}.tmp-{uuid.uuid4().hex[:12]}"
    jobs = [(cfg, split, i, tmp) for split in SPLITS for i in range(getattr(cfg.splits, split))]
    try:
        tmp.mkdir()
        for split in SPLITS:
            (tmp / split).mkdir()
        with Progress(f"synth {cfg.name}", "generate", len(jobs), "seq", show=progress) as bar:
            if num_workers > 1 and len(jobs) > 1:
                context = _pool_context()
                workers = min(num_workers, len(jobs))
                with ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init) as pool:
                    records = []
                    for record in pool.map(_job, jobs):
                        records.append(record)
                        bar.advance()
            else:
                records = []
                for job in jobs:
                    records.append(_job(job))
                    bar.advance()
        write_attributes_sidecar(tmp / ATTRIBUTES_CSV, {r["name"]: r["attributes"] for r in records})
        summary = _summary(root, h, records, created=True, seconds=0.0)
        manifest = {
            "format": FORMAT,
            "generator_version": GENERATOR_VERSION,
            "config_hash": h,
            "config": config_dict(cfg),
            "summary": {
                k: v for k, v in summary.as_dict().items() if k not in ("root", "created", "seconds")
            },
            "sequences": records,
        }
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        if root.exists():
            trash = root.parent / f".{root.name}.old-{uuid.uuid4().hex[:12]}"
            os.replace(root, trash)
            os.replace(tmp, root)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(tmp, root)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return SynthSummary(**{**summary.as_dict(), "seconds": time.perf_counter() - started})
