"""SynthConfig: presets compose under the Hydra schema, validation names the knob, hashing."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf

from uavfuse.data.synth.config import (
    SynthAppConfig,
    SynthConfig,
    as_synth_config,
    config_hash,
    validate_config,
)
from uavfuse.data.synth.trajectory import check_nominal_geometry
from uavfuse.errors import ConfigError

CONF = Path(__file__).resolve().parents[2] / "conf"


def preset(name: str) -> SynthConfig:
    return as_synth_config(OmegaConf.load(CONF / "synth" / f"{name}.yaml"))


@pytest.mark.parametrize("name", ["tiny", "default", "paper"])
def test_presets_are_valid_and_named(name):
    cfg = preset(name)
    validate_config(cfg)
    check_nominal_geometry(cfg)
    assert cfg.name == name


def test_geometry_without_room_for_out_of_view_events_is_refused():
    cfg = SynthConfig()
    cfg.visible.hfov_deg = 40.0
    cfg.infrared.offset_deg = [0.0, 0.0]
    cfg.infrared.hfov_deg = 30.0  # narrower and shorter than the visible view: nothing beyond its edges
    cfg.infrared.height = 160
    with pytest.raises(ConfigError, match="presence.visible"):
        check_nominal_geometry(cfg)
    with pytest.raises(ConfigError, match="size_px"):
        check_nominal_geometry(as_synth_config({"target": {"size_px": [10.0, 400.0]}}))


def test_default_preset_is_the_dataclass_default():
    assert config_hash(preset("default")) == config_hash(SynthConfig())


def test_preset_sizes_match_their_purpose():
    tiny, default, paper = preset("tiny"), preset("default"), preset("paper")
    assert (tiny.splits.train, tiny.splits.val, tiny.splits.test) == (2, 1, 1)
    assert (tiny.visible.width, tiny.visible.height, tiny.infrared.width, tiny.infrared.height) == (
        96,
        64,
        80,
        64,
    )
    assert default.visible.width * 9 == default.visible.height * 16  # 16:9
    assert default.infrared.width * 4 == default.infrared.height * 5  # 5:4
    train_frames = default.splits.train * sum(default.n_frames) / 2
    assert 1200 <= train_frames <= 2000  # ~1500 training frames per modality (DESIGN.md section 8)
    assert (paper.splits.train, paper.splits.val, paper.splits.test) == (160, 67, 91)
    assert (paper.visible.width, paper.visible.height, paper.infrared.width, paper.infrared.height) == (
        1920,
        1080,
        640,
        512,
    )


def test_struct_mode_rejects_unknown_keys_and_bad_types():
    with pytest.raises(ConfigError, match="bogus"):
        as_synth_config({"bogus": 1})
    with pytest.raises(ConfigError, match="size_px"):
        as_synth_config({"target": {"size_px": ["x", 2]}})
    schema = OmegaConf.structured(SynthAppConfig)
    with pytest.raises(Exception, match="nope"):
        schema.synth.nope = 1


def test_interpolated_seed_resolves_against_the_app_root():
    app = OmegaConf.merge(OmegaConf.structured(SynthAppConfig), {"seed": 7, "synth": {"seed": "${seed}"}})
    assert as_synth_config(app.synth).seed == 7


@pytest.mark.parametrize(
    ("override", "knob"),
    [
        ({"n_frames": [10, 5]}, "n_frames"),
        ({"visible": {"width": 97}}, "visible.width"),
        ({"presence": {"visible": 0.0}}, "presence.visible"),
        ({"presence": {"ov_share": 0.7, "oc_share": 0.5}}, "presence.oc_share"),
        ({"presence": {"oc_share": 0.0}}, "presence.oc_share"),
        ({"attributes": {"tc_contrast": {"easy": 0.1, "mid": 0.25, "hard": 0.5}}}, "attributes.tc_contrast"),
        ({"attributes": {"tc_contrast": {"extreme": 0.05}}}, "attributes.tc_contrast"),
        ({"attributes": {"tc_tier_weights": [0, 0, 0]}}, "attributes.tc_tier_weights"),
        ({"attributes": {"sv_ratio": 1.0}}, "attributes.sv_ratio"),
        ({"attributes": {"fm_speed": 0.005}}, "attributes.fm_speed"),
        ({"motion": {"scale_wobble": 1.0}}, "motion.scale_wobble"),
        ({"target": {"squash": [0.5, 0.2]}}, "target.squash"),
    ],
)
def test_validation_names_the_knob(override, knob):
    with pytest.raises(ConfigError, match=knob.replace(".", r"\.")):
        validate_config(as_synth_config(override))


def test_hash_is_stable_and_sensitive():
    a, b = SynthConfig(), SynthConfig()
    assert config_hash(a) == config_hash(b)
    b.scene.wind_px = 0.31
    assert config_hash(a) != config_hash(b)
    c = SynthConfig(seed=1)
    assert config_hash(a) != config_hash(c)
