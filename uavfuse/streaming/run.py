"""One ``detect`` run: a paired input streamed through the detectors and the method, written to ``out/``.

Outputs (written into a temporary folder that becomes ``out/`` only when the run completes,
:func:`uavfuse.staging.staged_dir`):

- ``frames.jsonl``: one JSON object per paired frame — ``frame``, ``emitted`` (the gate reported the
  drone), ``box`` (the reported ``[x, y, w, h]`` in the pixels of the stream it came from, null when
  nothing is reported), ``source`` (the stream dynamic modality selection chose, null when no stream
  detected), the fused ``b_uav``, ``b_bg``, ``u``, ``conflict`` (C between the visible and infrared
  opinions; null with one stream) and ``sigma2`` (σ̂² of the selected box; null when none), and
  ``streams.<modality>.{box, b_uav, b_bg, u, sigma2}``, each stream's own detection (box null, σ̂² null
  when it detected nothing); with detect-track also ``state`` (``DETECT`` or ``TRACK``: the branch that
  decided the frame, whose fused opinion and box the frame reports).
- ``annotated.mp4`` (unless ``video`` is off): :mod:`uavfuse.streaming.annotate` per frame, ``mp4v``.
- ``summary.json``: frames, wall seconds, ``first_batch_seconds`` (from the start of the run to the first
  decided batch: readers started, first frames decoded, first forward pass), ``fps.end_to_end`` (paired
  frames ÷ wall time from the first decode to the last write) and ``fps.model`` (paired frames ÷ the time
  inside the networks' forward passes), the rule (method, λ, encoding, θ_cls and where θ came from),
  ``acc`` (Anti-UAV Acc of the sequence under the evaluation's protocol, null without labels), the number
  of reported frames and whatever the caller adds under ``about`` (weights, device).

Drawing, encoding and writing run in a thread behind the detector (:class:`uavfuse.streaming.threads.Sink`),
so they overlap the next batch's forward pass.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from uavfuse.console import Progress
from uavfuse.errors import DatasetError
from uavfuse.fusion.methods import LAMBDA_METHODS
from uavfuse.staging import staged_dir
from uavfuse.streaming.annotate import FusedView, StreamView, annotate, canvas_size
from uavfuse.streaming.inputs import PairedInput
from uavfuse.streaming.pipeline import BatchDecisions, Rule, StreamingDetector
from uavfuse.streaming.threads import Sink
from uavfuse.switching.loop import DetectTrack

FRAMES_FILE = "frames.jsonl"
VIDEO_FILE = "annotated.mp4"
SUMMARY_FILE = "summary.json"
DEFAULT_FPS = 25.0


def _number(value: float) -> float | None:
    """JSON has no NaN or infinity: those become null."""
    return float(value) if math.isfinite(value) else None


def _box(row: np.ndarray) -> list[float] | None:
    return None if np.isnan(row).any() else [float(v) for v in row]


def frame_rows(decided: BatchDecisions) -> list[dict[str, Any]]:
    """The ``frames.jsonl`` objects of one decided batch (module docs)."""
    out, paired = decided.out, decided.paired
    rows = []
    for i, frame in enumerate(paired.frame.tolist()):
        source = int(out.source[i])
        streams = {
            m: {
                "box": _box(s.box[i]),
                "b_uav": float(s.belief[i, 0]),
                "b_bg": float(s.belief[i, 1]),
                "u": float(s.uncertainty[i]),
                "sigma2": _number(s.sigma2[i]),
            }
            for m, s in paired.streams.items()
        }
        emitted = bool(decided.emitted[i])
        rows.append(
            {
                "frame": frame,
                "emitted": emitted,
                "box": _box(out.box[i]) if emitted else None,
                "source": out.modalities[source] if source >= 0 else None,
                "b_uav": float(out.belief[i, 0]),
                "b_bg": float(out.belief[i, 1]),
                "u": float(out.uncertainty[i]),
                "conflict": _number(decided.conflict[i]),
                "sigma2": _number(out.sigma2[i]),
                "streams": streams,
                **({} if decided.track is None else {"state": "TRACK" if decided.track[i] else "DETECT"}),
            }
        )
    return rows


def _annotated(decided: BatchDecisions, rows: list[dict[str, Any]], label: str, size) -> list[np.ndarray]:
    frames = []
    for i, row in enumerate(rows):
        views = {
            m: StreamView(
                decided.batch.originals[m][i],
                None if s["box"] is None else np.asarray(s["box"]),
                s["b_uav"],
                s["u"],
                math.inf if s["sigma2"] is None else s["sigma2"],
            )
            for m, s in row["streams"].items()
        }
        conflict = math.nan if row["conflict"] is None else row["conflict"]
        fused = FusedView(
            label,
            row["b_uav"],
            row["b_bg"],
            row["u"],
            conflict,
            row["source"],
            row["emitted"],
            row.get("state"),
        )
        frames.append(annotate(views, fused, size))
    return frames


class _Writer:
    """Writes each decided batch's rows and, when ``video``, its annotated frames into ``folder``."""

    def __init__(self, folder: Path, source: PairedInput, modalities, label: str, video: bool) -> None:
        self.label = label
        self.jsonl = open(folder / FRAMES_FILE, "w", encoding="utf-8")  # noqa: SIM115 (closed in close())
        self.video = None
        self.emitted = 0
        if video:
            sizes = {m: source.streams[m].info.frame_size for m in modalities}
            self.size = canvas_size(sizes)
            path = folder / VIDEO_FILE
            self.video = cv2.VideoWriter(
                str(path), cv2.VideoWriter_fourcc(*"mp4v"), source.fps or DEFAULT_FPS, self.size
            )
            if not self.video.isOpened():
                self.close()
                raise DatasetError(f"{path}: OpenCV cannot write an mp4v video here")

    def __call__(self, decided: BatchDecisions) -> None:
        rows = frame_rows(decided)
        self.jsonl.write("".join(json.dumps(row) + "\n" for row in rows))
        self.emitted += int(decided.emitted.sum())
        if self.video is not None:
            for image in _annotated(decided, rows, self.label, self.size):
                self.video.write(image)

    def close(self) -> None:
        self.jsonl.close()
        if self.video is not None:
            self.video.release()


def rule_label(rule: Rule) -> str:
    """The rule as the header line names it, in ASCII (OpenCV's fonts have no Greek), e.g.
    ``dbf lambda=1 vacuous theta=0.35``."""
    method = rule.method
    lam = f" lambda={method.lam:g}" if method.name in LAMBDA_METHODS else ""
    theta = "" if rule.theta is None else f" theta={rule.theta:g}"
    return f"{method.name}{lam} {method.encoding}{theta}"


def run_detect(
    source: PairedInput,
    detector: StreamingDetector,
    rule: Rule,
    out: str | Path,
    *,
    batch_size: int = 1,
    video: bool = True,
    progress: bool = True,
    about: Mapping[str, Any] | None = None,
    tracking: DetectTrack | None = None,
) -> dict[str, Any]:
    """Stream ``source`` through ``detector`` under ``rule`` (or detect-track, ``tracking``) into ``out``
    (module docs); returns the summary that ``summary.json`` holds."""
    out = Path(out).expanduser()
    started, model_started = time.perf_counter(), detector.clock.seconds
    acc = first_batch = None
    counter = Progress("detect", source.name, source.num_frames, "frames", show=progress, min_seconds=10.0)
    with staged_dir(out) as folder:
        writer = _Writer(folder, source, tuple(detector.models), rule_label(rule), video)
        try:
            with counter, Sink(writer, depth=2) as sink:
                for decided in detector.decide(source, rule, batch_size, tracking):
                    if first_batch is None:
                        first_batch = time.perf_counter() - started
                    sink.put(decided)
                    acc = decided.acc if acc is None else acc + decided.acc
                    counter.advance(len(decided.emitted))
        finally:
            writer.close()
        seconds = time.perf_counter() - started
        model_seconds = detector.clock.seconds - model_started
        frames = counter.done
        summary = {
            "input": {
                "name": source.name,
                "streams": {m: str(source.streams[m].info.path) for m in detector.models},
            },
            "frames": frames,
            "emitted_frames": writer.emitted,
            "seconds": seconds,
            "first_batch_seconds": first_batch,
            "fps": {
                "end_to_end": frames / seconds if seconds > 0 else None,
                "model": frames / model_seconds if model_seconds > 0 else None,
            },
            "method": rule.method.name,
            "lambda": rule.method.lam,
            "encoding": rule.method.encoding,
            "theta_cls": rule.theta,
            "acc_variant": rule.acc_variant,
            "acc": None if acc is None else float(acc.acc()[0]),
            "batch_size": batch_size,
            "video": bool(video),
            **dict(about or {}),
        }
        (folder / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary
