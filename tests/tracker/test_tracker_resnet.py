"""SiamCAR's architecture (``backbone: resnet50``): ResNet-50's modified layout and shapes, the 127/255/25
geometry, the input SiamCAR's weights expect, checkpoint loading from a local file (both layouts, the head
conversions checked against SiamCAR's own outputs, clear errors), and its backbone's training from an epoch
on (its learning rates: ``test_tracker_optim``)."""

import math

import lightning as L
import pytest
import torch
from split_factory import write_tiny_split
from torch.nn import functional as F
from torch.utils.data import DataLoader
from trainer_factory import quiet_trainer

from uavfuse.data import AntiUAVDataset, FrameCache
from uavfuse.data.stream import normalise_images
from uavfuse.detector import YOLOv5
from uavfuse.errors import CheckpointError, ConfigError
from uavfuse.stages.tracker import TrackerStage, TrackerStageConfig
from uavfuse.tracker.checkpoint import load_siamcar_checkpoint
from uavfuse.tracker.geometry import SIAMCAR
from uavfuse.tracker.model import siamcar_tracker
from uavfuse.tracker.pairs import TrackingPairs
from uavfuse.tracker.resnet import SiamCARBackbone, SiamCARResNet
from uavfuse.workflow.networks import tracker_network

TINY = {"width": 8, "blocks": (1, 1, 1, 1), "adjusted": 32}  # same strides and geometry, tiny widths


def tiny(**heads):
    torch.manual_seed(0)
    return siamcar_tracker(**TINY, **heads).eval()


def test_resnet50_has_siamcars_layout_and_parameter_count():
    net = SiamCARResNet()
    shapes = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    assert shapes["conv1.weight"] == (64, 3, 7, 7) and net.conv1.padding == (0, 0)
    assert shapes["layer1.0.downsample.0.weight"] == (256, 64, 1, 1)
    assert shapes["layer2.0.downsample.0.weight"] == (512, 256, 3, 3)  # 3×3 shortcuts from layer 2 on
    assert shapes["layer3.0.downsample.0.weight"] == (1024, 512, 3, 3)
    assert shapes["layer4.0.downsample.0.weight"] == (2048, 1024, 3, 3)
    assert [len(layer) for layer in (net.layer1, net.layer2, net.layer3, net.layer4)] == [3, 4, 6, 3]
    conv = lambda c: (c.stride[0], c.padding[0], c.dilation[0])  # noqa: E731
    assert conv(net.layer2[0].conv2) == (2, 0, 1)  # a stride-2 3×3 conv without padding
    assert conv(net.layer3[0].conv2) == (1, 1, 1) and conv(net.layer3[1].conv2) == (1, 2, 2)
    assert conv(net.layer4[0].conv2) == (1, 2, 2) and conv(net.layer4[1].conv2) == (1, 4, 4)
    assert conv(net.layer3[0].downsample[0]) == (1, 1, 1) and conv(net.layer4[0].downsample[0]) == (1, 2, 2)
    # ResNet-50's 23.5 M weights, plus what its 3×3 shortcuts add over 1×1 ones
    added = 8 * (256 * 512 + 512 * 1024 + 1024 * 2048)
    assert sum(p.numel() for p in net.parameters()) == 23_508_032 + added


def test_the_siamcar_geometry_template_7x7_search_31x31_response_25x25():
    net = tiny(gaussian=True, evidential=True)
    assert net.geometry == SIAMCAR
    with torch.no_grad():
        template = net.backbone(torch.rand(2, 3, 127, 127))
        assert template.shape == (2, 3 * 32, 7, 7)  # 15×15, centre-cropped as SiamCAR's adjust layer
        assert net.backbone(torch.rand(1, 3, 255, 255)).shape == (1, 96, 31, 31)
        out = net.track(template, torch.rand(2, 3, 255, 255))
    assert out.cls.shape == out.cen.shape == (2, 1, 25, 25)
    assert out.ltrb.shape == out.log_var.shape == (2, 4, 25, 25) and out.evidence.shape == (2, 2, 25, 25)
    assert len(net.cls_tower) == 12 and isinstance(net.cls_tower[1], torch.nn.GroupNorm)
    assert net.cls.bias.item() == pytest.approx(-math.log(99))  # SiamCAR's prior 0.01
    with pytest.raises(ValueError, match="expected a search crop"):
        net.track(template, torch.rand(2, 3, 128, 128))


def test_the_backbone_sees_the_0_255_bgr_pixels_siamcars_weights_expect():
    backbone = SiamCARBackbone(**TINY)
    seen = {}
    backbone.body.register_forward_pre_hook(lambda module, args: seen.setdefault("x", args[0]))
    image = torch.randint(0, 256, (1, 3, 127, 127), dtype=torch.uint8)
    backbone(normalise_images(image))
    torch.testing.assert_close(seen["x"], image.flip(1).float(), atol=2e-4, rtol=0)


def _official(net):
    """A state dict in SiamCAR's key layout (checkpoint module docs) for ``net``'s widths, random values."""
    gen = torch.Generator().manual_seed(3)
    rand = lambda v: torch.randn(v.shape, generator=gen) * 0.1 if v.is_floating_point() else v.clone()  # noqa: E731
    state = {f"backbone.{k}": rand(v) for k, v in net.backbone.body.state_dict().items()}
    for i, adjust in enumerate(net.backbone.adjust):
        state |= {f"neck.downsample{i + 2}.downsample.{k}": rand(v) for k, v in adjust.state_dict().items()}
    state |= {f"down.{k}": rand(v) for k, v in net.fuse.state_dict().items()}
    for ours, theirs in (("cls_tower", "cls_tower"), ("box_tower", "bbox_tower")):
        tower = getattr(net, ours).state_dict()
        state |= {f"car_head.{theirs}.{k}": rand(v) for k, v in tower.items()}
    channels = net.cls.in_channels
    for name, out in (("cls_logits", 2), ("bbox_pred", 4), ("centerness", 1)):
        state[f"car_head.{name}.weight"] = rand(torch.empty(out, channels, 3, 3))
        state[f"car_head.{name}.bias"] = rand(torch.empty(out))
    return {k: v.abs() + 0.5 if k.endswith("running_var") else v for k, v in state.items()}


def test_a_siamcar_model_loads_and_gives_siamcars_outputs(tmp_path):
    net, state = tiny(gaussian=True), None
    state = _official(net)
    path = tmp_path / "model_general.pth"
    torch.save({"state_dict": {f"module.{k}": v for k, v in state.items()}, "epoch": 20}, path)
    var_before = [p.clone() for p in net.var.parameters()]
    loaded = load_siamcar_checkpoint(net, path)
    assert "backbone.body.layer4.0.conv2.weight" in loaded and "fuse.weight" in loaded
    torch.testing.assert_close(
        net.backbone.body.layer2[0].downsample[0].weight, state["backbone.layer2.0.downsample.0.weight"]
    )
    torch.testing.assert_close(
        net.backbone.adjust[1][1].running_var, state["neck.downsample3.downsample.1.running_var"]
    )
    assert all(torch.equal(a, b) for a, b in zip(var_before, net.var.parameters(), strict=True))
    # SiamCAR's heads computed by hand on the same tower features
    template, search = torch.rand(1, 3, 127, 127), torch.rand(1, 3, 255, 255)
    with torch.no_grad():
        out = net(template, search)
        features = net.fuse(_xcorr(net, template, search))
        cls_features, box_features = net.cls_tower(features), net.box_tower(features)
        logits = F.conv2d(
            cls_features, state["car_head.cls_logits.weight"], state["car_head.cls_logits.bias"], padding=1
        )
        boxes = torch.exp(
            F.conv2d(
                box_features, state["car_head.bbox_pred.weight"], state["car_head.bbox_pred.bias"], padding=1
            )
        )
    torch.testing.assert_close(
        torch.sigmoid(out.cls[:, 0]), logits.softmax(dim=1)[:, 1], atol=1e-5, rtol=1e-4
    )
    torch.testing.assert_close(out.ltrb, boxes, atol=1e-4, rtol=1e-4)  # both in search-crop pixels


def _xcorr(net, template, search):
    from uavfuse.tracker.model import depthwise_xcorr

    return depthwise_xcorr(net.backbone(search), net.backbone(template))


def test_a_backbone_only_file_sets_the_resnet_alone(tmp_path):
    net = tiny()
    body = {k: v + 1.0 if v.is_floating_point() else v for k, v in net.backbone.body.state_dict().items()}
    path = tmp_path / "resnet50.model"
    torch.save({**body, "fc.weight": torch.zeros(1000, 64), "fc.bias": torch.zeros(1000)}, path)
    towers = net.cls_tower[0].weight.clone()
    loaded = load_siamcar_checkpoint(net, path)
    assert all(k.startswith("backbone.body.") for k in loaded)
    torch.testing.assert_close(net.backbone.body.conv1.weight, body["conv1.weight"])
    assert torch.equal(net.cls_tower[0].weight, towers)


def test_bad_checkpoints_name_the_file_and_key_and_change_nothing(tmp_path):
    net = tiny()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        load_siamcar_checkpoint(net, tmp_path / "absent.pth")
    (tmp_path / "text.pth").write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match="text.pth: not a readable torch checkpoint"):
        load_siamcar_checkpoint(net, tmp_path / "text.pth")
    state = _official(net)
    # torchvision's ImageNet ResNet-50 has 1×1 shortcuts where SiamCAR's are 3×3
    wrong = dict(state, **{"backbone.layer2.0.downsample.0.weight": torch.zeros(128, 32, 1, 1)})
    torch.save(wrong, tmp_path / "wrong.pth")
    with pytest.raises(
        CheckpointError, match=r"wrong.pth: 'backbone.body.layer2.0.downsample.0.weight' has shape"
    ):
        load_siamcar_checkpoint(net, tmp_path / "wrong.pth")
    torch.save(dict(state, **{"rpn_head.weight": torch.zeros(1)}), tmp_path / "rpn.pth")
    with pytest.raises(CheckpointError, match="'rpn_head.weight' is not part of SiamCAR's model"):
        load_siamcar_checkpoint(net, tmp_path / "rpn.pth")
    torch.save({k: v for k, v in state.items() if not k.startswith("down.")}, tmp_path / "partial.pth")
    with pytest.raises(CheckpointError, match="partial.pth: 2 tracker keys are missing"):
        load_siamcar_checkpoint(net, tmp_path / "partial.pth")
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())


@pytest.mark.slow  # trains a tracker stage
def test_the_backbone_trains_only_from_its_epoch_at_its_scale(tmp_path):
    root = write_tiny_split(tmp_path / "data")
    pairs = TrackingPairs(
        AntiUAVDataset(root, "train"),
        "infrared",
        FrameCache(tmp_path / "cache"),
        length=32,
        seed=2,
        geometry=SIAMCAR,
    )
    template, search, box = pairs[0]
    assert template.shape == (3, 127, 127) and search.shape == (3, 255, 255)
    assert 0 <= box[0] < box[2] <= 255 and 0 <= box[1] < box[3] <= 255
    net = tiny()
    cfg = TrackerStageConfig(
        epochs=2,
        pairs_per_epoch=16,
        batch_size=8,
        train_backbone=True,
        backbone_from_epoch=1,
        backbone_lr_scale=0.1,
    )
    stage = TrackerStage(net, cfg)
    layer2, stem, adjust = (
        m.weight.clone()
        for m in (net.backbone.body.layer2[0].conv1, net.backbone.body.conv1, net.backbone.adjust[0][0])
    )
    changed = []

    class Watch(L.Callback):
        def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
            changed.append(not torch.equal(layer2, net.backbone.body.layer2[0].conv1.weight))

    trainer = quiet_trainer(max_steps=cfg.total_steps, callbacks=[Watch()])
    trainer.fit(stage, DataLoader(pairs, batch_size=8))
    assert changed == [False, False, True, True]  # epoch 0 frozen, epoch 1 training
    assert torch.equal(stem, net.backbone.body.conv1.weight)  # the stem and layer 1 never train
    assert not torch.equal(adjust, net.backbone.adjust[0][0].weight)  # the neck trains from the start
    groups = trainer.optimizers[0].param_groups
    assert groups[1]["base_lr"] == pytest.approx(0.1 * groups[0]["base_lr"])


def test_a_stage_starts_from_the_same_network_in_any_process():
    from uavfuse.studies.detect_track.trackers import stage_network

    detector = YOLOv5.variant("tiny", levels=(3, 4), gaussian=True, evidential=True)
    torch.manual_seed(1)  # what earlier work left in the generator must not matter
    first = stage_network("detector", detector, 0, None, None).state_dict()
    torch.rand(7)
    second = stage_network("detector", detector, 0, None, None).state_dict()
    assert all(torch.equal(first[k], second[k]) for k in first)
    other = stage_network("detector", detector, 1, None, None).state_dict()
    assert not torch.equal(first["cls.weight"], other["cls.weight"])  # the seed decides the fresh heads


def test_the_study_builds_either_architecture():
    detector = YOLOv5.variant("tiny", levels=(3, 4), gaussian=True, evidential=True)
    assert tracker_network("detector", detector).geometry.template == 64
    with pytest.raises(ConfigError, match="detect_track.backbone must be one of"):
        tracker_network("vgg16", detector)
