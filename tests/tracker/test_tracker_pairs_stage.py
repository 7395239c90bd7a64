"""Tracker training data and stages: pairs put the labelled target where their box says; each phase trains
only its own part, and the SiamCAR phase lowers its loss on the tiny split."""

import numpy as np
import pytest
import torch
from split_factory import write_tiny_split
from torch.utils.data import DataLoader
from trainer_factory import quiet_trainer

from uavfuse.data import AntiUAVDataset, FrameCache
from uavfuse.data.stream import normalise_images
from uavfuse.detector import YOLOv5
from uavfuse.errors import ConfigError
from uavfuse.stages.configs import tracker_optim
from uavfuse.stages.tracker import TrackerStage, TrackerStageConfig
from uavfuse.tracker.geometry import DETECTOR, STRIDE
from uavfuse.tracker.loss import siamcar_loss, tracker_targets
from uavfuse.tracker.model import SiamTracker, detector_backbone
from uavfuse.tracker.pairs import TrackingPairs
from uavfuse.tracker.verify import VerificationHead, box_crops, drifted_boxes

TEMPLATE, SEARCH, VERIFY = DETECTOR.template, DETECTOR.search, DETECTOR.verify


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pairs")
    root = write_tiny_split(tmp / "data")  # bright (230) boxes on dark noise (< 60)
    dataset = AntiUAVDataset(root, "train")
    return TrackingPairs(dataset, "infrared", FrameCache(tmp / "cache"), length=64, gap=3, shift=0.1, seed=1)


def test_a_pair_shows_the_target_inside_its_box(pairs):
    template, search, box = pairs[5]
    assert template.shape == (3, TEMPLATE, TEMPLATE) and search.shape == (3, SEARCH, SEARCH)
    assert template.dtype == search.dtype == torch.uint8
    x1, y1, x2, y2 = box.round().int().tolist()
    assert 0 <= x1 < x2 <= SEARCH and 0 <= y1 < y2 <= SEARCH
    inside = search[0, y1 + 1 : y2 - 1, x1 + 1 : x2 - 1].float().mean()
    outside = search[0].float().mean()
    assert inside > 150 > 80 > outside  # the bright target fills the box, not the crop
    centre = (
        template[0, TEMPLATE // 2 - 2 : TEMPLATE // 2 + 2, TEMPLATE // 2 - 2 : TEMPLATE // 2 + 2]
        .float()
        .mean()
    )
    assert centre > 150  # the template is centred on the target
    assert torch.equal(pairs[5][2], box)  # an item is a function of (seed, index)


def _tracker(**heads):
    torch.manual_seed(0)
    detector = YOLOv5.variant("tiny", levels=(3, 4))
    return SiamTracker(detector_backbone(detector), **heads)


def _fit(stage, pairs, steps):
    trainer = quiet_trainer(max_steps=steps)
    trainer.fit(stage, DataLoader(pairs, batch_size=8, shuffle=False))


def _loss(tracker, pairs):
    template, search, box = next(iter(DataLoader(pairs, batch_size=32)))
    with torch.no_grad():
        out = tracker.eval()(normalise_images(template), normalise_images(search))
    return siamcar_loss(out, tracker_targets(box, DETECTOR))["total"].item()


@pytest.mark.slow  # trains a tracker stage
def test_the_siamcar_phase_lowers_its_loss_and_keeps_the_backbone(pairs):
    tracker = _tracker(gaussian=True, evidential=True)
    backbone = [p.detach().clone() for p in tracker.backbone.parameters()]
    heads = [p.detach().clone() for p in (*tracker.var.parameters(), *tracker.evi.parameters())]
    before = _loss(tracker, pairs)
    _fit(
        TrackerStage(tracker, TrackerStageConfig(phase="siamcar", max_steps=40, optim=tracker_optim(0.02))),
        pairs,
        40,
    )
    assert _loss(tracker, pairs) < before
    assert all(torch.equal(a, b) for a, b in zip(backbone, tracker.backbone.parameters(), strict=True))
    assert all(
        torch.equal(a, b)
        for a, b in zip(heads, (*tracker.var.parameters(), *tracker.evi.parameters()), strict=True)
    )


@pytest.mark.slow  # trains a tracker stage
@pytest.mark.parametrize("phase", ["gaussian", "evidential"])
def test_the_uncertainty_phases_train_only_their_head(pairs, phase):
    tracker = _tracker(gaussian=True, evidential=True)
    head = tracker.var if phase == "gaussian" else tracker.evi
    others = {
        n: p.detach().clone() for n, p in tracker.named_parameters() if not n.startswith(("var.", "evi."))
    }
    start = [p.detach().clone() for p in head.parameters()]
    _fit(TrackerStage(tracker, TrackerStageConfig(phase=phase, max_steps=4)), pairs, 4)
    assert any(not torch.equal(a, b) for a, b in zip(start, head.parameters(), strict=True))
    assert all(torch.equal(p, others[n]) for n, p in tracker.named_parameters() if n in others)
    buffers = dict(tracker.named_buffers())
    assert all(np.isfinite(v.numpy()).all() for v in buffers.values() if v.is_floating_point())


def test_a_phase_needs_its_head_and_a_known_name():
    with pytest.raises(ConfigError, match="needs a tracker with the gaussian head"):
        TrackerStage(_tracker(), TrackerStageConfig(phase="gaussian"))
    with pytest.raises(ConfigError, match="needs a tracker with the verify head"):
        TrackerStage(_tracker(), TrackerStageConfig(phase="verify"))
    with pytest.raises(ConfigError, match="phase must be one of"):
        TrackerStageConfig(phase="drift")


@pytest.mark.slow  # trains a tracker stage
def test_the_verify_phase_learns_to_tell_the_target_from_a_drifted_box(pairs):
    torch.manual_seed(0)  # a plain stride-8 conv: a random YOLOv5's features fade to constants by P3
    backbone = torch.nn.Sequential(torch.nn.Conv2d(3, 16, STRIDE, STRIDE), torch.nn.SiLU())
    tracker = SiamTracker(backbone, verification=True)
    _fit(
        TrackerStage(
            tracker, TrackerStageConfig(phase="verify", max_steps=60, optim=tracker_optim(0.01, "adam"))
        ),
        pairs,
        60,
    )
    template, search, box = (
        normalise_images(t) if t.dtype == torch.uint8 else t
        for t in next(iter(DataLoader(pairs, batch_size=32)))
    )
    with torch.no_grad():
        reference = VerificationHead.embed(
            backbone, torch.nn.functional.interpolate(template, size=VERIFY, mode="bilinear")
        )
        on_target = tracker.verifier(
            reference, VerificationHead.embed(backbone, box_crops(search, box, VERIFY))
        )
        drifted = box_crops(search, drifted_boxes(box, torch.Generator().manual_seed(5)), VERIFY)
        off_target = tracker.verifier(reference, VerificationHead.embed(backbone, drifted))
    assert (on_target[:, 0] > on_target[:, 1]).float().mean() > 0.8  # uav evidence on the target
    assert (off_target[:, 1] > off_target[:, 0]).float().mean() > 0.8  # background evidence off it
