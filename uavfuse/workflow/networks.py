"""The networks of a trained study's artifacts, built and loaded without the training framework.

What inference reads (``uavfuse detect``, the records, the robustness and detect-track studies, the
benches): a detector stage's network with its EMA weights (:func:`load_stage_model`), the gate
(:func:`load_gate`), a tracker stage's network (:func:`load_tracker`), and the fresh networks training
starts from (:func:`baseline_model`, :func:`tracker_network`). Weights load with ``weights_only=True``
onto the CPU; the caller moves the network to its device.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from uavfuse.config import ModelConfig
from uavfuse.detector import YOLOv5, load_yolov5_state_dict
from uavfuse.errors import ConfigError
from uavfuse.evidential import GateMLP
from uavfuse.tracker.model import BACKBONES, SiamTracker, detector_tracker, siamcar_tracker
from uavfuse.workflow.artifacts import Artifact

WEIGHTS_FILE = "weights.pt"  # a network artifact's payload: its state_dict

STAGE_HEADS: dict[str, dict[str, bool]] = {
    "baseline": {},
    "gaussian": {"gaussian": True},
    "evidential": {"gaussian": True, "evidential": True},
}
"""The heads each detector stage's network has on top of the baseline (``YOLOv5`` constructor flags)."""


def baseline_model(model: ModelConfig, anchors: Any, **heads: bool) -> YOLOv5:
    """The baseline network, initialised from ``model.init_from`` when given; ``heads`` add a later
    stage's heads to it (``gaussian`` / ``evidential`` flags, :data:`STAGE_HEADS`; none by default)."""
    net = YOLOv5(
        model.depth_multiple,
        model.width_multiple,
        model.num_classes,
        anchors=anchors,
        levels=tuple(model.levels),
        evidence_activation=model.evidence_activation,
        **heads,
    )
    if model.init_from is not None:
        load_yolov5_state_dict(net, Path(model.init_from).expanduser())
    return net


def load_stage_model(artifact: Artifact, **overrides: Any) -> YOLOv5:
    """The network of a detector-stage artifact with its EMA weights (``weights_only=True``); ``overrides``
    change constructor flags (e.g. ``gaussian=True`` to grow a head; new heads keep their init)."""
    config = dict(artifact.meta["result"]["model"])
    config.update(overrides)
    net = YOLOv5(**config)
    load_yolov5_state_dict(net, artifact.path / WEIGHTS_FILE, load_anchors=True)
    return net


def load_gate(artifact: Artifact) -> GateMLP:
    """The trained GateMLP of a gate artifact (``weights_only=True``), in eval mode."""
    gate = GateMLP(**artifact.meta["result"]["gate"])
    gate.load_state_dict(torch.load(artifact.path / WEIGHTS_FILE, map_location="cpu", weights_only=True))
    return gate.eval()


def tracker_network(backbone: str, detector: YOLOv5) -> SiamTracker:
    """A fresh tracker with every head of the ``backbone`` architecture (on a copy of ``detector``'s P3
    layers, or SiamCAR's ResNet-50 with ``detector``'s evidence activation)."""
    heads = {"gaussian": True, "evidential": True, "verification": True}
    if backbone == "detector":
        return detector_tracker(detector, **heads)
    if backbone == "resnet50":
        return siamcar_tracker(detector.config.get("evidence_activation", "relu"), **heads)
    raise ConfigError(f"detect_track.backbone must be one of {BACKBONES}, got {backbone!r}")


def load_tracker(artifact: Artifact, detector: Artifact) -> SiamTracker:
    """The tracker of a tracker-stage artifact (the architecture it records, the artifact's weights)."""
    net = tracker_network(artifact.meta["result"]["tracker"]["backbone"], load_stage_model(detector))
    net.load_state_dict(torch.load(artifact.path / WEIGHTS_FILE, map_location="cpu", weights_only=True))
    return net.eval()
