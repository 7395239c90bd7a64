"""A random tiny evidential detector made confident by hand: it detects on every frame (shared by the
inference, robustness and streaming tests, which need detections whatever the frames show), a variant
whose opinion varies with the image, and a model stored as a stage's weights artifact."""

import torch

from uavfuse.detector import YOLOv5
from uavfuse.workflow.artifacts import Artifact, ArtifactStore
from uavfuse.workflow.networks import WEIGHTS_FILE

ANCHORS = [[[6, 6], [8, 8], [10, 10]], [[12, 12], [16, 16], [20, 20]]]


def confident_model() -> YOLOv5:
    """Random tiny detector whose objectness and uav evidence are pushed up, so every frame detects."""
    torch.manual_seed(0)
    model = YOLOv5.variant("tiny", levels=(3, 4), anchors=ANCHORS, gaussian=True, evidential=True)
    with torch.no_grad():
        for conv in model.detect.m:
            conv.bias.view(model.num_anchors, -1)[:, 4] = 4.0
        for conv in model.detect.evi:
            conv.bias.view(model.num_anchors, 2)[:, 0] = 8.0
    return model.eval()


def varied_model(gain: float = 30.0) -> YOLOv5:
    """:func:`confident_model` whose opinion and σ̂² depend on the image: a random network's activations
    fade to ~1e-6 by the heads, so batch norm is recalibrated on random inputs (unit-scale features) and
    the evidence head's weights are multiplied by ``gain`` (box sizes kept at the anchors')."""
    model = confident_model()
    torch.manual_seed(1)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.reset_running_stats()
            module.momentum = None  # a cumulative average over the calibration batches
    model.train()
    with torch.no_grad():
        for _ in range(4):
            model(torch.randn(4, 3, 64, 96))
        for conv in model.detect.evi:
            conv.weight.mul_(gain)
        for conv in model.detect.m:  # box sizes stay the anchors' (unit-scale features would collapse them)
            conv.weight.view(model.num_anchors, -1, *conv.weight.shape[1:])[:, 2:4] = 0.0
    return model.eval()


def stored_weights(store: ArtifactStore, stage: str, model: YOLOv5, tag: str) -> Artifact:
    """``model`` stored as a ``stage`` weights artifact in ``store`` (state dict and config, as a stage)."""

    def build(workdir):
        torch.save(model.state_dict(), workdir / WEIGHTS_FILE)
        return {"model": model.config}

    return store.get_or_build(stage, {"test": tag}, build)[0]
