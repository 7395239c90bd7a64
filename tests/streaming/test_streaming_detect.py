"""How ``uavfuse detect`` picks its method and loads weight files into the study's architecture."""

import pytest
import torch
from detector_factory import ANCHORS, confident_model
from hydra import initialize_config_dir
from omegaconf import OmegaConf
from study_factory import CONF

from uavfuse.config import register_configs
from uavfuse.detector import YOLOv5
from uavfuse.errors import ConfigError
from uavfuse.streaming.detect import choose_method, file_detector, paired_input, study_config


@pytest.fixture(scope="module")
def smoke():
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        yield study_config("smoke", [])


def test_the_default_method_fuses_two_streams_and_runs_one_on_its_own():
    assert choose_method(None, ("visible", "infrared")) == "dbf"
    assert choose_method(None, ("infrared",)) == "ir" and choose_method(None, ("visible",)) == "rgb"
    assert choose_method("dms", ("visible", "infrared")) == "dms"
    with pytest.raises(ConfigError, match="method=dbf needs the visible video"):
        choose_method("dbf", ("infrared",))
    with pytest.raises(ConfigError, match="unknown method"):
        choose_method("best", ("infrared",))


def test_an_unknown_study_and_mixed_inputs_are_errors(smoke, tmp_path):
    with pytest.raises(ConfigError, match=r"study=nope: .*experiment/nope.*the studies: default, "):
        study_config("nope", [])  # composed inside the smoke fixture's Hydra context
    cfg = OmegaConf.create({"sequence": str(tmp_path), "visible": "a.mp4", "infrared": None})
    with pytest.raises(ConfigError, match="either sequence=<folder> or visible=/infrared="):
        paired_input(cfg)


def test_a_weight_file_of_the_study_architecture_loads_with_its_anchors(smoke, tmp_path):
    model = confident_model()  # the smoke study's network: tiny widths, P3/P4
    path = tmp_path / "ir.pt"
    torch.save(model.state_dict(), path)
    net = file_detector(smoke, "infrared", str(path))
    torch.testing.assert_close(net.anchors_px, torch.tensor(ANCHORS, dtype=torch.float32))
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        torch.testing.assert_close(net(x).evidence[0], model(x).evidence[0])


def test_weight_files_of_another_variant_or_without_heads_name_the_file(smoke, tmp_path):
    other = tmp_path / "yolov5n.pt"
    torch.save(YOLOv5.variant("n", levels=(3, 4), gaussian=True, evidential=True).state_dict(), other)
    with pytest.raises(ConfigError, match=r"yolov5n\.pt: cannot load .*wrong variant"):
        file_detector(smoke, "infrared", str(other))
    plain = tmp_path / "baseline.pt"
    torch.save(YOLOv5.variant("tiny", levels=(3, 4), anchors=ANCHORS).state_dict(), plain)
    with pytest.raises(ConfigError, match=r"baseline\.pt: not a .* evidential-stage detector.*both heads"):
        file_detector(smoke, "visible", str(plain))
    with pytest.raises(ConfigError, match=r"absent\.pt: checkpoint file not found"):
        file_detector(smoke, "visible", str(tmp_path / "absent.pt"))
