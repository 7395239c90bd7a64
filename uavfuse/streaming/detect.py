"""``uavfuse detect``: a trained study's detectors, fusion and gate on a video pair (``DetectConfig``).

What the command uses, all looked up read-only (it trains and evaluates nothing):

- the study: ``experiments/<study>.yaml`` composed with ``study_overrides``, for its input sizes, its
  confidence threshold, its architecture and where its artifacts are;
- the detectors: the study's evidential-stage weights of ``seed`` for each stream (its manifest), or
  ``weights.<modality>`` files loaded into the study's architecture. A file must hold every tensor of
  that network, heads included (an evidential-stage state_dict): any other variant is an error naming it;
- θ_cls: ``auto`` reads the θ the study's evaluation calibrated on val for this method, λ and encoding,
  recorded in the study's manifest (:mod:`uavfuse.workflow.trained`); a number is used as given. Explicit
  weight files need a number, since the study never evaluated them;
- the gate MLP (``method=gated``): the study's gate of ``seed`` for the encoding;
- with ``tracking=peak|verify``: the detect-track study's trackers of ``seed`` and its switching
  thresholds for this method on the default data (the manifest's ``detect_track`` part): the frames are
  then decided by detect-track (:class:`uavfuse.switching.loop.DetectTrack`), the loop
  that study runs, and ``frames.jsonl`` and the video show each frame's state.

The run itself is :func:`uavfuse.streaming.run.run_detect`.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
from hydra import compose
from hydra.errors import MissingConfigException
from omegaconf import DictConfig

from uavfuse.config import check_study_config, eval_config, stream_group
from uavfuse.console import say
from uavfuse.data.stream import resolve_img_size
from uavfuse.detector import YOLOv5, load_yolov5_state_dict, resolve_device
from uavfuse.errors import ConfigError
from uavfuse.evaluation.scoring import check_theta
from uavfuse.evidential import ENCODINGS
from uavfuse.fusion.methods import (
    FUSION_ORDER,
    LAMBDA_METHODS,
    STREAM_METHODS,
    Method,
    check_method,
    required_modalities,
)
from uavfuse.streaming.inputs import PairedInput, open_sequence, open_videos
from uavfuse.streaming.pipeline import Rule, StreamingDetector
from uavfuse.streaming.run import rule_label, run_detect
from uavfuse.switching.loop import DetectTrack
from uavfuse.switching.switcher import Thresholds
from uavfuse.tracker.runtime import VERIFICATION_STAGE, VERIFICATIONS, StreamTracker
from uavfuse.workflow.networks import baseline_model, load_gate, load_stage_model, load_tracker
from uavfuse.workflow.trained import TrainedSeed

OWN_METHOD = {modality: method for method, modality in STREAM_METHODS.items()}


def study_config(study: str, overrides: list[str]) -> DictConfig:
    """The composed config of ``experiments/<study>.yaml`` under ``overrides``."""
    try:
        cfg = compose(config_name="config", overrides=[f"experiment={study}", *overrides])
    except MissingConfigException as err:
        lines = str(err).splitlines()
        known = [line.strip() for line in lines if line.startswith("\t") and "provider=" not in line]
        raise ConfigError(f"study={study}: {lines[0]} (the studies: {', '.join(known)})") from err
    check_study_config(cfg)
    return cfg


def paired_input(cfg: DictConfig) -> PairedInput:
    """The videos (``visible``, ``infrared``) or the ``sequence`` folder of the command."""
    if cfg.sequence is not None:
        if cfg.visible is not None or cfg.infrared is not None:
            raise ConfigError("detect takes either sequence=<folder> or visible=/infrared= videos, not both")
        return open_sequence(cfg.sequence)
    return open_videos({"visible": cfg.visible, "infrared": cfg.infrared})


def choose_method(method: str | None, modalities: tuple[str, ...]) -> str:
    """``method``, or by default ``dbf`` with two streams and the stream's own with one; a method that
    needs a stream the input lacks is a ConfigError."""
    if method is None:
        return OWN_METHOD[modalities[0]] if len(modalities) == 1 else "dbf"
    needed = required_modalities(check_method(method), modalities)
    missing = [m for m in needed if m not in modalities]
    if missing:
        raise ConfigError(
            f"method={method} needs the {' and '.join(missing)} video; the input has {list(modalities)}"
        )
    return method


def _placeholder_anchors(levels: int, per_level: int) -> list:
    """Anchors of the right shape, overwritten by the file's (their values never matter)."""
    return np.tile((8.0 * np.arange(1, per_level + 1))[None, :, None], (levels, 1, 2)).tolist()


def file_detector(study: DictConfig, modality: str, path: str) -> YOLOv5:
    """The study's network for ``modality`` (both heads), every tensor (anchors too) loaded from ``path``."""
    model = stream_group(study, modality, "model")
    anchors = (
        model.anchors
        if isinstance(model.anchors, list)
        else _placeholder_anchors(len(model.levels), model.anchors_per_level)
    )
    net = baseline_model(dataclasses.replace(model, init_from=None), anchors, gaussian=True, evidential=True)
    report = load_yolov5_state_dict(net, Path(path).expanduser(), load_anchors=True)
    if report.missing or report.skipped:
        keys = ", ".join([*report.missing, *report.skipped][:4])
        raise ConfigError(
            f"{path}: not a {model.name} evidential-stage detector of the study (wrong variant?): "
            f"{keys} missing or of another shape; detect needs both heads (Gaussian and evidential)"
        )
    return net.eval()


def detectors(cfg: DictConfig, study: DictConfig, streams: tuple[str, ...]):
    """``({modality: network}, {modality: where its weights are}, the opened seed or None)``: the
    ``weights.*`` files when given for every stream, else the evidential-stage detectors of ``cfg.seed``
    in the study's manifest."""
    files = {m: cfg.weights.get(m) for m in streams}
    if all(files.values()):
        paths = {m: Path(files[m]).expanduser() for m in streams}
        models = {m: file_detector(study, m, str(path)) for m, path in paths.items()}
        return models, {m: str(path) for m, path in paths.items()}, None
    if any(files.values()):
        raise ConfigError(f"weights: give a file for every stream the method reads ({list(streams)}) or none")
    trained = TrainedSeed.open(study.paths.artifacts, study.study, int(cfg.seed))
    artifacts = {m: trained.detector(m) for m in streams}
    return (
        {m: load_stage_model(a) for m, a in artifacts.items()},
        {m: str(a.path) for m, a in artifacts.items()},
        trained,
    )


def study_rule(
    cfg: DictConfig, study: DictConfig, method: str, trained: TrainedSeed | None
) -> tuple[Rule, str]:
    """The decision rule and where its θ_cls came from (``given`` or ``mlflow run <id>``, the study's
    evaluation that calibrated it); θ ``auto`` and the ``gated`` method's gate need the study's own
    detectors (no ``weights.*`` files)."""
    theta = check_theta(cfg.theta_cls)
    lam = float(cfg.lam) if method in LAMBDA_METHODS else float(eval_config(study).default_lambda)
    rule_method = Method(method, lam, cfg.encoding)  # the λ of the study's evaluation of ``method``
    gate, source = None, "given"
    look_up = theta is None and cfg.tracking is None  # detect-track's thresholds replace the output gate
    if theta is None and not look_up:
        source = "not used (detect-track decides)"
    if method == "gated" or look_up:
        if trained is None:
            raise ConfigError(
                "with weights.* files pass theta_cls=<number> and a method other than gated: the study's "
                "calibrated θ and its gate belong to its own detectors"
            )
        if method == "gated":
            gate = load_gate(trained.gate(cfg.encoding))
        if look_up:
            theta, run_id = trained.theta(rule_method)
            source = f"mlflow run {run_id}"
    theta = None if theta is None else float(theta)
    return Rule(rule_method, theta, gate, eval_config(study).acc_variant), source


def detect(cfg: DictConfig, started: float | None = None) -> dict[str, Any]:
    """Run the command (module docs); returns the summary it wrote to ``<out>/summary.json``. Its
    ``startup_seconds`` times the start (``time.perf_counter`` seconds): ``imports`` from ``started`` (when
    the command began, None: not timed) to this call, ``config`` the input and the study's config,
    ``weights`` the networks, θ, gate and trackers (on the device); ``first_batch_seconds`` follows."""
    entered = time.perf_counter()
    source = paired_input(cfg)
    method = choose_method(cfg.method, tuple(m for m in FUSION_ORDER if m in source.streams))
    if cfg.encoding not in ENCODINGS:
        raise ConfigError(f"encoding must be one of {ENCODINGS}, got {cfg.encoding!r}")
    if isinstance(cfg.batch_size, bool) or int(cfg.batch_size) < 1:
        raise ConfigError(f"batch_size must be >= 1, got {cfg.batch_size!r}")
    study = study_config(cfg.study, list(cfg.study_overrides))
    configured = time.perf_counter()
    streams = required_modalities(method, tuple(source.streams))
    models, weights, trained = detectors(cfg, study, streams)
    rule, theta_source = study_rule(cfg, study, method, trained)
    device = resolve_device(cfg.device or study.trainer.accelerator)
    detector = StreamingDetector(
        models,
        {m: resolve_img_size(m, (study.img_size or {}).get(m)) for m in streams},
        conf_thres=float(study.model.conf_thres),
        device=device,
        copy=False,  # loaded for this run only
    )
    origin = (
        "weight files" if any(cfg.weights.get(m) for m in streams) else f"study {study.study} seed {cfg.seed}"
    )
    say(
        f"[detect] {source.name}: {source.num_frames} paired frames of {', '.join(streams)}; "
        f"{rule_label(rule)} ({theta_source}); detectors of {origin}"
    )
    tracking = None if cfg.tracking is None else detect_track(cfg, rule, trained, streams, device)
    about = {"study": study.study, "seed": int(cfg.seed), "weights": weights, "theta_source": theta_source}
    about.update(device=str(device), tracking=cfg.tracking)
    if tracking is not None:
        about["thresholds"] = dataclasses.asdict(tracking.switch.thresholds)
    about["startup_seconds"] = {
        "imports": None if started is None else entered - started,
        "config": configured - entered,
        "weights": time.perf_counter() - configured,
    }
    return run_detect(
        source,
        detector,
        rule,
        cfg.out,
        batch_size=int(cfg.batch_size),
        video=bool(cfg.video),
        about=about,
        tracking=tracking,
    )


def detect_track(
    cfg: DictConfig, rule: Rule, trained: TrainedSeed | None, streams: tuple[str, ...], device
) -> DetectTrack:
    """Detect-track of ``rule.method`` with the detect-track study's trackers of ``cfg.seed`` for
    ``cfg.tracking`` (``peak`` / ``verify``) and its thresholds calibrated on default val (both from the
    study's manifest)."""
    if cfg.tracking not in VERIFICATIONS:
        raise ConfigError(f"tracking must be null or one of {VERIFICATIONS}, got {cfg.tracking!r}")
    if trained is None:
        raise ConfigError(
            "tracking= needs the study's own detectors (its trackers are built on them), not weights.*"
        )
    thresholds = Thresholds(**trained.thresholds(rule.method.name, f"detect_track_{cfg.tracking}"))
    trackers = {}
    for m in streams:
        stage = trained.trackers(m)[VERIFICATION_STAGE[cfg.tracking]]
        trackers[m] = StreamTracker(load_tracker(stage, trained.detector(m)), device, cfg.tracking)
    return DetectTrack(rule.method, thresholds, trackers, gate=rule.gate)
